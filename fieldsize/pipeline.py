"""The one frame loop: source -> detect -> sample -> size (-> mass -> world) -> fruit stage -> sinks,
with time per stage."""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import time
from array import array
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldsize.errors import SinkError
from fieldsize.opencv_threads import opencv_on_callers_thread
from fieldsize.ordered_pool import OrderedPool
from fieldsize.types import Flag, Frame, FrameResult

if TYPE_CHECKING:
    from fieldsize.depth_check import DepthCheck
    from fieldsize.fruit_stage import FruitStage
    from fieldsize.mass import MassModel
    from fieldsize.protocols import Detector, Sampler, Sink, Sizer
    from fieldsize.world import WorldFrame

STAGES = ("decode", "align", "detect", "sample", "size", "track", "log")


@functools.lru_cache(maxsize=4096)
def _flag_names(value: int) -> tuple[str, ...]:
    """The names of the flags set in `value`, in Flag order (a survey meets a handful of combinations)."""
    return tuple(flag.name.lower() for flag in Flag if flag.value and value & flag.value)  # type: ignore[union-attr]


@dataclass
class SurveyStats:
    """What a survey did: counts, sizes for the summary, and milliseconds spent per stage."""

    frames: int = 0
    empty_depth_frames: int = 0  # frames whose depth image holds no valid pixel at all
    detections: int = 0
    not_fruit: int = 0  # detections the depth check found not to be fruit (never sized into the summary)
    references: int = 0  # reference objects of known size (the `reference` sampler): never counted as fruit
    sized: int = 0
    # every sized detection's values, 8 bytes each (a long survey keeps them all for the summary)
    heights_mm: array[float] = field(default_factory=lambda: array("d"))
    widths_mm: array[float] = field(default_factory=lambda: array("d"))
    masses_g: array[float] = field(default_factory=lambda: array("d"))
    classes: dict[str, int] = field(default_factory=dict)
    flags: dict[str, int] = field(default_factory=dict)
    stage_ms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    wall_s: float = 0.0
    workers: int = 1  # frames measured at once
    fruits: int | None = None  # fused tracks, when the survey tracks fruit
    fruits_sized: int | None = None
    tracks_not_fruit: int | None = None  # tracks left out of the fruit table: their sightings were not fruit
    tracks_unverified: int | None = None  # tracks left out: never judged by the depth check nor measured
    fruit_tables: int | None = None  # fruit tables the fruit stage made (periodic and final)
    camera_paths: int | None = None  # camera paths it estimated for them
    fruit_table_ms: float | None = None  # time it spent on them, in all
    registration: dict[str, Any] | None = None  # fieldsize.registration_check's summary, for frames with depth

    def add(self, result: FrameResult) -> None:
        self.frames += 1
        if not result.frame.depth.any():
            self.empty_depth_frames += 1
        self.detections += len(result)
        m = result.measurements
        not_fruit = (result.flags & int(Flag.NOT_FRUIT)) != 0
        self.not_fruit += int(not_fruit.sum())
        reference = (result.flags & int(Flag.REFERENCE)) != 0
        self.references += int(reference.sum())
        ok = np.isfinite(m.height_mm) & np.isfinite(m.width_mm) & ~not_fruit & ~reference
        self.sized += int(ok.sum())
        self.heights_mm.extend(m.height_mm[ok].tolist())
        self.widths_mm.extend(m.width_mm[ok].tolist())
        if m.mass_g is not None:
            self.masses_g.extend(m.mass_g[ok].tolist())
        for name in result.detections.class_name:
            self.classes[str(name)] = self.classes.get(str(name), 0) + 1
        for value in result.flags:
            for key in _flag_names(int(value)):
                self.flags[key] = self.flags.get(key, 0) + 1

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else math.nan

    def ms_per_frame(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {stage: ms / n for stage, ms in self.stage_ms.items()}

    def to_dict(self) -> dict[str, Any]:
        def stats(values: Sequence[float]) -> dict[str, float | None]:
            if not values:
                return {"mean": None, "sd": None}
            a = np.asarray(values)
            return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if a.size > 1 else 0.0}

        return {
            "frames": self.frames,
            "empty_depth_frames": self.empty_depth_frames,
            "detections": self.detections,
            "not_fruit": self.not_fruit,
            "references": self.references,
            "sized": self.sized,
            "height_mm": stats(self.heights_mm),
            "width_mm": stats(self.widths_mm),
            "mass_g": stats(self.masses_g) if self.masses_g else None,
            "fruits": self.fruits,
            "fruits_sized": self.fruits_sized,
            "tracks_not_fruit": self.tracks_not_fruit,
            "tracks_unverified": self.tracks_unverified,
            "fruit_tables": self.fruit_tables,
            "camera_paths": self.camera_paths,
            "fruit_table_ms": None if self.fruit_table_ms is None else round(self.fruit_table_ms, 2),
            "registration": self.registration,
            "classes": self.classes,
            "flags": self.flags,
            "frames_per_s": None if math.isnan(self.fps) else round(self.fps, 2),
            "workers": self.workers,
            "ms_per_frame": {k: round(v, 3) for k, v in self.ms_per_frame().items()},
        }


@dataclass(frozen=True)
class Measuring:
    """The per-frame chain: detect, sample depth, size, then the optional depth check (is it a fruit at
    all?), mass model and world frame."""

    detector: Detector
    sampler: Sampler
    sizer: Sizer
    mass: MassModel | None = None
    world: WorldFrame | None = None
    depth_check: DepthCheck | None = None

    def measure(self, frame: Frame, timings: dict[str, float]) -> FrameResult:
        t0 = time.perf_counter()
        detections = self.detector.detect(frame)
        weak = (detections.flags & int(Flag.WEAK_EVIDENCE)) != 0
        if weak.any():  # offered for the depth check to confirm: without one, none is kept
            detections = detections[self.depth_check.confirmed(frame, detections) if self.depth_check else ~weak]
        t1 = time.perf_counter()
        samples = self.sampler.sample(frame, detections)
        t2 = time.perf_counter()
        measurements = self.sizer.size(frame, detections, samples)
        if self.depth_check is not None:
            measurements = self.depth_check.apply(frame, detections, measurements)
        if self.mass is not None:
            measurements = self.mass.apply(measurements)
        if self.world is not None:
            measurements = self.world.apply(measurements)
        timings.update(detect=(t1 - t0) * 1e3, sample=(t2 - t1) * 1e3, size=(time.perf_counter() - t2) * 1e3)
        return FrameResult(frame, detections, samples, measurements, timings)


class FrameWriteError(SinkError):
    """A sink could not take a frame; the message names the frame. `kept`: every output but the failing
    sink's file holds it (see write_frame)."""

    def __init__(self, message: str, kept: bool = False) -> None:
        super().__init__(message)
        self.kept = kept


def write_frame(sinks: Sequence[Sink], result: FrameResult) -> None:
    """Hand one frame to every sink, so that all of them end at the same frame whatever fails.

    A sink that fails to take a frame keeps none of it (a file is cut back to the frame before). The
    sinks before it then give the frame back (`undo_last_write`: detections.csv is cut back, the manifest
    uncounts it), and so does the failing one where it can, and FrameWriteError is raised. Only the
    recording cannot give a frame back: once it holds the frame, the sinks after it take it all the same
    (the manifest keeps counting a frame its file failed to record; the survey's end writes the file
    again), and the error says `kept`."""
    failure: SinkError | None = None
    for k, sink in enumerate(sinks):
        try:
            sink.write(result)
        except SinkError as exc:
            if failure is None and all(hasattr(s, "undo_last_write") for s in sinks[:k]):
                for taken in (sink, *reversed(sinks[:k])):
                    undo = getattr(taken, "undo_last_write", None)
                    if undo is not None:
                        with contextlib.suppress(SinkError):  # one that cannot be cut back is closed now
                            undo()
                raise FrameWriteError(f"{exc}, at frame {result.frame.index}") from None
            failure = failure or exc
    if failure is not None:
        raise FrameWriteError(f"{failure}, at frame {result.frame.index}", kept=True)


def run(
    frames: Iterable[Frame],
    measuring: Measuring,
    sinks: Sequence[Sink],
    fruit_stage: FruitStage | None = None,
    *,
    source_timings: Mapping[str, float] | None = None,
    on_frame: Callable[[FrameResult, SurveyStats], None] | None = None,
    max_frames: int | None = None,
    stats: SurveyStats | None = None,
    interruptible: Callable[[], AbstractContextManager[Any]] = contextlib.nullcontext,
    workers: int = 1,
    make_measuring: Callable[[], Measuring] | None = None,
) -> SurveyStats:
    """Measure every frame and hand each result to every sink as soon as it is done.

    `source_timings` is the source's running total of decode/align time, read after each frame. The
    stats object is updated in place, so a caller that catches an exception still has the counts.
    `fruit_stage` sets each detection's track id, and now and then the fruit table, before the sinks
    see the frame. The survey's end (the final fruit table, the sinks' `finish`) is not run here:
    fieldsize.survey_end.

    `interruptible` makes the region where the loop waits for the next frame (fieldsize.signals): a signal
    is raised there at once, and one noted while a frame was in flight is raised there, once every sink
    has the frame.

    With `workers` > 1 and `make_measuring` (a factory of measuring chains: one per worker thread, as
    plugins need not be thread-safe), that many frames are measured at once (fieldsize.ordered_pool); the
    tracker and the sinks still take them one at a time, in frame order. An interrupt then lets the frames
    in flight finish and hands them to the sinks before it is raised; a frame whose measuring fails ends
    the survey at the frame before it, as it would one frame at a time.

    A sink with a `prepare(frame)` method is told of each frame as it arrives, before it is measured (the
    recording starts encoding its images then, on a helper thread); it still takes the frame in `write`.
    """
    stats = stats if stats is not None else SurveyStats()
    preparers = [prepare for prepare in (getattr(sink, "prepare", None) for sink in sinks) if prepare is not None]
    seen_source = dict(source_timings or {})
    start = time.perf_counter()

    def arriving() -> Iterator[Frame]:
        for frame in itertools.islice(frames, max_frames):
            if source_timings is not None:
                for stage in ("decode", "align"):
                    total = source_timings.get(stage, 0.0)
                    stats.stage_ms[stage] += total - seen_source.get(stage, 0.0)
                    seen_source[stage] = total
            for prepare in preparers:
                prepare(frame)
            yield frame

    def measured_by(chain: Measuring) -> Callable[[Frame], FrameResult]:
        return lambda frame: chain.measure(frame, {})

    def commit(result: FrameResult) -> None:
        timings = result.timings_ms
        t3 = time.perf_counter()
        if fruit_stage is not None:
            result = fruit_stage.track(result)
        t4 = time.perf_counter()
        timings["track"] = (t4 - t3) * 1e3
        try:
            write_frame(sinks, result)
        except FrameWriteError as exc:
            if exc.kept:
                stats.add(result)
            raise
        timings["log"] = (time.perf_counter() - t4) * 1e3
        for stage, ms in timings.items():
            stats.stage_ms[stage] += ms
        stats.add(result)
        stats.wall_s = time.perf_counter() - start
        if on_frame is not None:
            on_frame(result, stats)

    parallel = workers > 1 and make_measuring is not None
    # Workers side by side already fill the cores: OpenCV's own pool would only queue behind them.
    with opencv_on_callers_thread(parallel):
        pool: OrderedPool[Frame, FrameResult] | None = None
        if parallel:
            factory = make_measuring
            pool = OrderedPool(lambda: measured_by(factory()), workers, workers + 1)
            pool.feed(arriving())
        incoming = arriving() if pool is None else None
        measure = measured_by(measuring)
        try:
            while True:
                try:
                    with interruptible():
                        if pool is not None:
                            more = pool.wait()  # the workers measure while this thread waits; nothing is taken yet
                        else:
                            frame = next(incoming)  # type: ignore[arg-type]
                except StopIteration:
                    break
                except BaseException:
                    # A signal while waiting for the workers: the frames they were measuring are finished and kept.
                    if pool is not None:
                        for result in pool.close():
                            commit(result)
                    raise
                finally:
                    stats.wall_s = time.perf_counter() - start
                if pool is None:
                    commit(measure(frame))  # measured here, outside the interruptible wait: a frame always finishes
                elif not more:
                    break
                else:
                    commit(pool.take())  # a frame that failed raises here and ends the run at the frame before it
        finally:
            if pool is not None:
                pool.close()
    return stats
