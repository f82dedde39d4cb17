"""The fruit stage: tracking and its end, from track ids on every frame to the fused fruit table.

Every frame, the tracker gives each detection its track id. Now and then during the survey, and once at
its end, the tracks become the fruit table in three steps that share one camera path:

1. the camera's path along the row is estimated once, from all tracks so far (fieldsize.camera_motion);
2. the tracker joins the fragments of one fruit's track in that path's row frame (`Tracker.join`);
3. each joined track is fused into one fruit, positioned in the same row frame (fieldsize.fusion);
   a track whose sightings the depth check found not to be fruit is left out, and counted apart; so is
   one it could never judge that was never measured as a whole fruit either (fusion.unverifiable).

A run of a single frame (a photo) sizes each of its fruit from its one sighting (fusion's `min_sightings`
is 1 there; the iou-3d tracker confirms every track of a single frame); a static scene (no camera motion)
gives a still camera path.

A periodic table is due every `fusion.rewrite_every` frames, or MAX_TABLE_LAG_S seconds after the last
one if that comes first (a slow survey's fruits.csv, which holds the last table, stays about a second
behind its detections.csv, even after kill -9); either way the tables are spaced out so that making them
costs at most MAX_TABLE_SHARE of a long survey's time (each one solves the camera path and joins the
fragments of every track so far, so it grows with the survey, and a long survey's tables come further
apart). Fusing is incremental: a track whose sightings have not changed since the last table is not fused
again, only placed on the new camera path (fusion.FusionCache).
"""

from __future__ import annotations

import time
from dataclasses import replace

from fieldsize.camera_motion import CameraPath, estimate_camera_path
from fieldsize.fruit_table import FruitTable
from fieldsize.fusion import FusionCache, is_fruit, unverifiable
from fieldsize.fusion_options import FusionOptions
from fieldsize.protocols import Tracker
from fieldsize.tracks import Track
from fieldsize.types import FrameResult

MAX_TABLE_SHARE = 0.1
MAX_TABLE_LAG_S = 1.0


class FruitStage:
    def __init__(self, tracker: Tracker, options: FusionOptions, world: bool = False) -> None:
        self.tracker = tracker
        self.options = options
        self.world = world  # the measurements carry world positions (the survey has a mount)
        self.frames = 0
        self.tables = 0  # fruit tables made so far, the final one included
        self.path_solves = 0  # camera paths estimated so far: one per table
        self.table_ms = 0.0  # time spent making tables
        self.last_path: CameraPath | None = None
        self._final: FruitTable | None = None
        self._next_table = options.rewrite_every
        self._earliest_table = 1  # the first frame count at which the time cost lets a table be made
        self._last_table = (0, time.perf_counter())  # frame count and time when the last table was made
        self._table_clock: float | None = None  # when the last table was made, or the first frame came
        self._fusion = FusionCache()

    def track(self, result: FrameResult) -> FrameResult:
        """The frame with its detections' track ids, and the fruit table when one is due after it."""
        if self._final is not None:
            raise RuntimeError("the fruit stage has ended: no more frames can be tracked")
        ids = self.tracker.update(result)
        self.frames += 1
        result = replace(result, detections=replace(result.detections, track_id=ids))
        started = time.perf_counter()
        if self._table_clock is None:
            self._table_clock = started
        late = started - self._table_clock >= MAX_TABLE_LAG_S and self.frames >= self._earliest_table
        if self.frames < self._next_table and not late:
            return result
        table = self._table(self.tracker.tracks(), final=False)
        took = time.perf_counter() - started
        frames, since = self._last_table
        frames_per_second = (self.frames - frames) / max(started - since, 1e-9)
        budget = int(took / MAX_TABLE_SHARE * frames_per_second)  # frames that pay for this table's time
        self._next_table = self.frames + max(self.options.rewrite_every, budget)
        self._earliest_table = self.frames + max(1, budget)
        self._last_table = (self.frames, time.perf_counter())
        self._table_clock = self._last_table[1]
        return replace(result, fruits=table)

    def finish(self) -> FruitTable:
        """End every track and give the final fruit table (the same table when asked again)."""
        if self._final is None:
            self._final = self._table(self.tracker.finish(), final=True)
        return self._final

    def _table(self, tracks: list[Track], final: bool) -> FruitTable:
        started = time.perf_counter()
        path = estimate_camera_path(tracks)
        self.path_solves += 1
        self.last_path = path
        joined = self.tracker.join(tracks, path)
        fruit = [t for t in joined if is_fruit(t)]
        verified = [not unverifiable(t) for t in fruit]
        unchecked = [t for t, ok in zip(fruit, verified) if not ok]
        fruit = [t for t, ok in zip(fruit, verified) if ok]
        options = self.options
        if self.frames == 1 and options.min_sightings > 1:
            # a single frame (a photo) could size nothing: there each fruit is sized from its one sighting
            options = options.model_copy(update={"min_sightings": 1})
        fruits = self._fusion.fuse_all(fruit, options, path)
        self.tables += 1
        self.table_ms += (time.perf_counter() - started) * 1e3
        return FruitTable(tuple(fruits), self.frames, final, self.world,
                          not_fruit=len(joined) - len(fruit) - len(unchecked), unverified=len(unchecked))
