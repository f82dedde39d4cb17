"""Rebuilding a run's fruit table from its detections.csv (`fieldsize fuse RUN`), for a survey that was
killed (kill -9, power loss) before its final table, or whose fruits.csv is lost.

detections.csv holds every detection with the track id the tracker gave it, and nearly everything the
fruit stage keeps of a sighting (fieldsize.tracks.Sighting). The rebuild reads each track's sightings
back, has the run's own tracker (its name and options from the manifest) confirm and join them, and
makes the table with the fruit stage itself (fieldsize.fruit_stage: camera path, fragment joining,
fusion), so no second fusion exists. The camera's motion needs nothing beyond the tracks: the fruit
stage estimates it from them, as in the survey.

What detections.csv does not hold, and what the rebuild does instead (said in its output and manifest):
- the depth camera's focal length (fusion's stereo noise model): the manifest's source depth intrinsics;
- in files written before it had the column, the share of an occluded fruit's outline that was seen
  (`outline_visible`, from samplers that measure it): an occluded sighting then counts `occluded_weight`
  as much as a clear one, not that times the square of the share seen, so a fruit sized partly from
  occluded sightings may differ slightly in size (said as an approximation);
- the sampler's own depth uncertainty of a sighting ranged by a reference object: that cannot be made
  up, so a run with such sightings is not rebuilt.
Sizes and positions are read back as detections.csv rounds them (0.01 mm), so a rebuilt size may differ
from the survey's by about that much.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldsize.camera_motion import CameraPath
from fieldsize.errors import ConfigError, FieldsizeError, SourceError
from fieldsize.fruit_stage import FruitStage
from fieldsize.fruit_table import FruitTable
from fieldsize.fusion_options import FusionOptions
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag

WORLD = ("world_x_mm", "world_y_mm", "world_z_mm")
FLAG_BY_NAME = {f.name.lower(): int(f.value) for f in Flag if f.value}


class RebuildError(FieldsizeError):
    """The run's fruit table cannot be rebuilt from what its folder holds."""


@dataclass(frozen=True)
class Rebuilt:
    """A fruit table rebuilt from detections.csv, with what it rests on."""

    table: FruitTable
    detections: int  # detections.csv rows read
    tracked: int  # of them with a track id
    last_frame: int  # the last frame with a detection
    world: bool  # detections.csv has world columns
    approximations: list[str] = field(default_factory=list)  # what differs from the survey's own table


def flags_of(text: str, line: int) -> int:
    """The Flag bits of a detections.csv `flags` cell ('edge_cut|occluded')."""
    bits = 0
    for name in filter(None, text.split("|")):
        if name not in FLAG_BY_NAME:
            raise RebuildError(f"detections.csv line {line}: unknown flag in the flags column")
        bits |= FLAG_BY_NAME[name]
    return bits


def sighting_of(row: dict[str, Any], line: int, focal_px: float, world: bool) -> Sighting:
    """One detections.csv row as the Sighting the tracker made of that detection (fieldsize.tracks)."""

    def number(name: str) -> float:
        value = row.get(name, math.nan)
        return float(value) if value is not None else math.nan

    return Sighting(
        frame=int(row["frame"]),
        class_name=str(row["class_name"]),
        confidence=number("confidence"),
        center_mm=(number("x_mm"), number("y_mm"), number("z_mm")),
        height_mm=number("height_mm"),
        width_mm=number("width_mm"),
        mass_g=number("mass_g"),
        depth_valid_fraction=number("depth_valid_fraction"),
        flags=flags_of(str(row.get("flags") or ""), line),
        focal_px=focal_px,
        xyxy=(number("x1"), number("y1"), number("x2"), number("y2")),
        outline_visible=number("outline_visible"),  # NaN in older files, and where the sampler did not measure it
        world_mm=(number(WORLD[0]), number(WORLD[1]), number(WORLD[2])) if world else None,
        depth_rel_sigma=number("depth_rel_sigma"),
    )


def tracks_of(rows: list[dict[str, Any]], focal_px: float, world: bool) -> list[Track]:
    """The tracks detections.csv's track ids make, each with its sightings in frame order."""
    by_id: dict[int, list[Sighting]] = defaultdict(list)
    for line, row in enumerate(rows, start=2):
        track_id = int(row.get("track_id", -1))
        if track_id >= 0:
            by_id[track_id].append(sighting_of(row, line, focal_px, world))
    return [Track(i, sorted(by_id[i], key=lambda s: s.frame)) for i in sorted(by_id)]


class RecordedTracks:
    """A Tracker over tracks read back from detections.csv: it gives the tracks the run's tracker would
    have reported (those with `min_hits` sightings, where the tracker confirms tracks so), and joins
    fragments with the run's tracker itself."""

    def __init__(self, tracker: Any, tracks: list[Track], single_frame: bool) -> None:
        self.tracker = tracker
        min_hits = getattr(getattr(tracker, "config", None), "min_hits", 1)
        self.min_hits = 1 if single_frame else int(min_hits)
        self._tracks = [t for t in tracks if len(t.sightings) >= self.min_hits]

    def update(self, result: Any) -> Any:
        raise RuntimeError("recorded tracks take no new frames")

    def tracks(self) -> list[Track]:
        return list(self._tracks)

    def finish(self) -> list[Track]:
        return list(self._tracks)

    def join(self, tracks: list[Track], path: CameraPath) -> list[Track]:
        return self.tracker.join(tracks, path)


def _section(manifest: dict[str, Any], *keys: str) -> dict[str, Any]:
    node: Any = manifest
    for key in keys:
        node = node.get(key) if isinstance(node, dict) else None
    return node if isinstance(node, dict) else {}


def run_tracker(manifest: dict[str, Any]) -> Any:
    """The run's tracker, configured as the survey recorded it (plugins.tracker in the manifest)."""
    from fieldsize import registry

    entry = _section(manifest, "plugins", "tracker") or _section(manifest, "profile", "tracker")
    if not entry.get("name"):
        raise RebuildError("the run's profile has no tracker: detections.csv holds no track ids to make fruit of")
    try:
        return registry.load("trackers", str(entry["name"]), entry.get("options") or {}, "tracker.options")
    except ConfigError as exc:
        raise RebuildError(f"the run's tracker cannot be configured as recorded: {exc}") from None


def fusion_options(manifest: dict[str, Any]) -> FusionOptions:
    try:
        return FusionOptions.model_validate(_section(manifest, "profile", "fusion"))
    except ValueError:
        raise RebuildError("manifest.json: the profile's fusion options are not valid") from None


def depth_focal_px(manifest: dict[str, Any]) -> float:
    """The depth camera's focal length, for fusion's stereo noise model (what Sighting.focal_px holds)."""
    for key in ("depth_intrinsics", "color_intrinsics"):
        fx = _section(manifest, "source", key).get("fx")
        if isinstance(fx, (int, float)) and fx > 0:
            return float(fx)
    raise RebuildError("manifest.json names no camera focal length (source.depth_intrinsics): fusion needs it")


def rebuild_fruit_table(manifest: dict[str, Any], rows: list[dict[str, Any]]) -> Rebuilt:
    """The fruit table of a run from its manifest and detections.csv rows (fieldsize.review.run_state)."""
    if rows and "track_id" not in rows[0]:
        raise RebuildError("detections.csv has no track_id column (written before tracking): nothing to rebuild from")
    world = bool(rows) and all(name in rows[0] for name in WORLD)
    if any(int(r.get("track_id", -1)) >= 0 and Flag.RANGED_BY_REFERENCE.name.lower() in str(r.get("flags") or "")
           and not math.isfinite(float(r.get("depth_rel_sigma", math.nan))) for r in rows):
        raise RebuildError("detections.csv holds sightings ranged by a reference object, whose depth uncertainty "
                           "it does not record: their fruit cannot be rebuilt honestly")
    tracker = run_tracker(manifest)
    options = fusion_options(manifest)
    frames = max(_int(manifest.get("frames")), len({r["frame"] for r in rows}))
    tracks = tracks_of(rows, depth_focal_px(manifest), world)
    recorded = RecordedTracks(tracker, tracks, single_frame=frames == 1)
    stage = FruitStage(recorded, options, world=world)
    stage.frames = frames
    table = stage.finish()
    approximations = []
    occluded = sum(any(s.flags & int(Flag.OCCLUDED) and not math.isfinite(s.outline_visible) for s in t.sightings)
                   for t in recorded.tracks())
    if occluded and options.occluded_weight > 0 and "outline_visible" not in rows[0]:
        approximations.append(
            f"{occluded} of {len(recorded.tracks())} tracks have occluded sightings, weighted by occluded_weight alone (detections.csv does "
            "not record the share of the outline seen): their sizes may differ slightly from the survey's")
    if not _section(manifest, "source", "depth_intrinsics"):
        approximations.append("the depth camera's focal length is the colour camera's (the manifest has no depth "
                              "intrinsics): the 95% intervals' depth-noise share may differ")
    return Rebuilt(table, len(rows), sum(int(r.get("track_id", -1)) >= 0 for r in rows),
                   max((r["frame"] for r in rows), default=-1), world, approximations)


def _int(value: Any) -> int:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else 0


def manifest_entry(rebuilt: Rebuilt, at: str) -> dict[str, Any]:
    """What the manifest records of a rebuild (beside `fruit_table: rebuilt from detections.csv at ...`)."""
    table = rebuilt.table
    return {
        "at": at,
        "from": "detections.csv",
        "detections": rebuilt.detections,
        "detections_tracked": rebuilt.tracked,
        "last_frame": rebuilt.last_frame,
        "fruits": len(table),
        "fruits_sized": table.sized,
        "tracks_not_fruit": table.not_fruit,
        "tracks_unverified": table.unverified,
        "approximations": list(rebuilt.approximations),
    }


def write_rebuilt(run_dir: Path, manifest: dict[str, Any], rebuilt: Rebuilt, overwrite: bool) -> Path:
    """Write the rebuilt table to RUN/fruits.csv (an existing one only with `overwrite`) and record the
    rebuild and its counts in the manifest. Returns the fruits.csv written."""
    from fieldsize.sinks.fruits_csv import write_fruits_csv
    from fieldsize.sinks.manifest import jsonable, utc_now, write_json_atomically

    fruits_csv = run_dir / "fruits.csv"
    if fruits_csv.is_symlink():
        raise RebuildError(f"{fruits_csv} is a symbolic link: fieldsize writes only plain files in the run folder")
    if fruits_csv.exists() and not overwrite:
        raise RebuildError(f"{fruits_csv} exists: give --overwrite to replace it with the table rebuilt from "
                           "detections.csv")
    at = utc_now()
    write_fruits_csv(fruits_csv, rebuilt.table.fruits, world_columns=rebuilt.world)
    table = rebuilt.table
    updated = dict(manifest)
    updated["fruit_table"] = f"rebuilt from detections.csv at {at}"
    updated["fruit_table_rebuild"] = manifest_entry(rebuilt, at)
    updated["detections"] = max(_int(manifest.get("detections")), rebuilt.detections)
    stats = dict(manifest["stats"]) if isinstance(manifest.get("stats"), dict) else {}
    stats.update(fruits=len(table), fruits_sized=table.sized, tracks_not_fruit=table.not_fruit,
                 tracks_unverified=table.unverified)
    updated["stats"] = stats
    write_json_atomically(run_dir / "manifest.json", jsonable(updated))
    return fruits_csv


def read_run(run_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]], list[str]]:
    """The manifest and detections.csv rows of a run to rebuild, and notes on what was read; RebuildError
    when either is missing or corrupt, or a survey is still writing the run."""
    from fieldsize.review.run_state import Problems, read_detections, read_manifest, run_state

    if not run_dir.is_dir():
        raise SourceError(f"run folder not found: {run_dir}")
    problems = Problems()
    manifest = read_manifest(run_dir / "manifest.json", problems)
    rows, cut = read_detections(run_dir / "detections.csv", problems)
    if manifest is None or rows is None:
        raise RebuildError(f"cannot rebuild the fruit table of {run_dir}: {'; '.join(problems.lines)}")
    state = run_state(run_dir, manifest)
    if state.ended == "running":
        raise RebuildError(f"a survey (PID {state.pid}) is still writing {run_dir}: rebuild once it has ended")
    notes = ["the run was killed (its manifest still says running)" if state.ended == "killed"
             else f"the run's status: {state.status}"]
    if cut:
        notes.append("detections.csv ends in a row cut short (a killed survey): left out")
    return manifest, rows, notes
