"""A survey run: profile + input -> DIR/detections.csv, DIR/recording.rrd, DIR/manifest.json, and with a
tracker in the profile DIR/fruits.csv.

The stages: the source's frames, the measuring chain (fieldsize.pipeline.Measuring: detector, sampler,
sizer, mass model, world frame), the fruit stage (tracker, fragment joining, fusion), the sinks (write
only), and the survey's end (fieldsize.survey_end), which every sink sees however the survey ended.

Everything is written while frames are measured; when anything fails (a truncated recording, a full
disk, Ctrl-C, SIGTERM, SIGHUP) the outputs hold every finished frame, all of them the same frames, and
the manifest says how the run ended. One survey at a time writes into a folder (fieldsize.run_lock), and
never through a symbolic link.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from fieldsize import profile as profiles
from fieldsize import run_lock
from fieldsize.calibrate.gate import GateResult, check_gate, corrected_frames
from fieldsize.depth_check import DepthCheck
from fieldsize.earlier_run import RUN_FILES, RUN_MARKERS, EarlierRun, leftovers
from fieldsize.errors import FieldsizeError, SinkError, SourceError
from fieldsize.fruit_stage import FruitStage
from fieldsize.heap import limit_malloc_arenas
from fieldsize.pipeline import Measuring, SurveyStats, run
from fieldsize.read_ahead import DEPTH as READ_AHEAD
from fieldsize.read_ahead import ReadAhead
from fieldsize.registration_check import RegistrationCheck
from fieldsize.signals import Interrupted, SurveySignals, interrupt_status, signal_name
from fieldsize.sinks import CsvSink, FruitsSink, ManifestWriter, RerunSink
from fieldsize.sinks.manifest import describe_input
from fieldsize.sinks.output_files import refuse_link, remove_pending
from fieldsize.sources import open_source
from fieldsize.survey_end import end_survey
from fieldsize.types import FrameResult
from fieldsize.world import WorldFrame

DEFAULT_WORKERS = 2  # frames measured at once by default (OpenCV and onnxruntime release the GIL)

if TYPE_CHECKING:
    from fieldsize.protocols import Sink
    from fieldsize.sources.base import Source


@dataclass
class SurveyOutputs:
    out_dir: Path
    detections_csv: Path
    recording: Path | None
    manifest: Path
    fruits_csv: Path | None = None  # written only when the profile has a tracker
    warnings: list[str] = field(default_factory=list)  # calibration problems the profile lets pass


class RunExistsError(SinkError):
    """The output folder already holds a run, and the survey was not asked to replace it."""


def check_out_dir(out_dir: Path, overwrite: bool) -> None:
    """Refuse a folder that holds an earlier run unless `overwrite`: a run is never replaced silently;
    and one where a file the run writes is a symbolic link (the writes would land outside the folder)."""
    for name in (*RUN_FILES, run_lock.LOCK_NAME):
        refuse_link(out_dir / name)
    found = next((name for name in RUN_MARKERS if (out_dir / name).exists()), None)
    if found is not None and not overwrite:
        raise RunExistsError(
            f"{out_dir} already holds a run ({found}): choose another --out, or give --overwrite to replace it"
        )


@contextlib.contextmanager
def replacing(out_dir: Path, stats: SurveyStats, warn: Callable[[str], None],
              signals: SurveySignals | None) -> Iterator[Callable[[], None]]:
    """Replace the run in `out_dir` by the one made in the block: its files are set aside (EarlierRun) and
    removed once the new run commits its first frame (call the yielded `settle` after each frame, and
    the block's end calls it too), or put back as they were when the block ends with no frame committed
    (a FieldsizeError then says so in its one line, anything else with a warning)."""
    earlier = EarlierRun.set_aside(out_dir)
    if earlier is None:
        yield lambda: None
        return

    def settle() -> None:
        if stats.frames > 0 and earlier.discard():
            warn(f"replaced the earlier run in {out_dir}: its files were kept aside until this run's first frame, "
                 "and are now removed")

    if signals is not None:  # a second signal's exit at once: no frame yet means the earlier run comes back
        signals.on_exit_now(lambda signum: earlier.restore() if stats.frames == 0 else earlier.discard())
    try:
        yield settle
    except BaseException as exc:
        if stats.frames > 0 or not earlier.restore():
            settle()
            raise
        note = f"the earlier run in {out_dir} is kept as it was, as this run committed no frame"
        if isinstance(exc, FieldsizeError):
            try:
                noted = type(exc)(f"{exc} ({note})")
            except TypeError:  # an error class that takes more than its message
                noted = SinkError(f"{exc} ({note})")
            raise noted from exc
        warn(note)
        raise
    settle()


@contextlib.contextmanager
def made_out_dir(out_dir: Path) -> Iterator[None]:
    """Create `out_dir` and its missing parents; when the run fails before writing anything into them,
    remove the folders this run created, so that a failed run leaves no empty folder behind. A folder
    that was there before, or that holds anything, is never removed."""
    created = [p for p in (out_dir, *out_dir.parents) if not p.exists()]  # deepest first
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SinkError(f"cannot create output folder {out_dir}: {exc.strerror}") from None
    try:
        yield
    except BaseException:
        for folder in created:
            try:
                folder.rmdir()  # fails, and so keeps the folder, unless it is empty
            except OSError:
                break
        raise


def prepare_out_dir(out_dir: Path) -> SurveyOutputs:
    """The run's output paths (the folder is made when the input opens: made_out_dir)."""
    return SurveyOutputs(out_dir, out_dir / "detections.csv", out_dir / "recording.rrd", out_dir / "manifest.json")


class EmptyInputError(SourceError):
    """The input played to the end but held nothing to measure (no frames, or no depth at all)."""


def depth_free_samplers() -> list[str]:
    """The installed samplers that declare `needs_depth = False`."""
    from fieldsize import registry

    return [
        info.name
        for info in registry.discover(["samplers"])
        if info.ok and getattr(info.cls, "needs_depth", True) is False
    ]


def measuring_workers(asked: int | None, plugins: Sequence[object]) -> int:
    """Frames measured at once: `asked`, or by default two where the machine has two cores or more; one
    where a plugin declares `sequential = True` (it carries something from one frame to the next)."""
    if any(getattr(plugin, "sequential", False) for plugin in plugins):
        return 1
    if asked is not None:
        return max(1, asked)
    return min(DEFAULT_WORKERS, os.cpu_count() or 1)


def check_depth_input(measuring: Measuring, source: Source, input_spec: str, warn: Callable[[str], None]) -> Measuring:
    """For an input without depth (colour images alone, `source.has_depth` False): refuse it when the
    profile's sampler needs depth (it does unless it declares `needs_depth = False`); else the measuring
    chain without the depth check, which would find nothing to look at."""
    if getattr(source, "has_depth", True):
        return measuring
    sampler = measuring.sampler
    if getattr(sampler, "needs_depth", True):
        name = getattr(sampler, "plugin_name", type(sampler).__name__)
        free = [f"'{n}'" for n in depth_free_samplers()]
        example = f", e.g. one with sampler {' or '.join(free)}" if free else ""
        raise SourceError(
            f"this profile's sampler '{name}' needs depth; the input has none ({input_spec} holds colour images "
            f"only): use a profile whose sampler needs no depth{example}"
        )
    if measuring.depth_check is not None:
        warn(f"{input_spec} has no depth: the profile's depth check is off for this survey")
        return dataclasses.replace(measuring, depth_check=None)
    return measuring


def check_measured(stats: SurveyStats, input_spec: str, has_depth: bool = True) -> None:
    if stats.frames == 0:
        raise EmptyInputError(f"{input_spec} holds no frames")
    if has_depth and stats.empty_depth_frames == stats.frames:
        raise EmptyInputError(
            f"depth is empty (all zero) in all {stats.frames} frames of {input_spec}: "
            "nothing could be located (is the depth stream recorded and the emitter on?)"
        )


def end_quietly(sinks: list[Sink], stats: SurveyStats, status: str, fruit_stage: FruitStage | None) -> None:
    """End the survey after a failure without letting a second failure (a full disk) hide the first."""
    try:
        end_survey(sinks, stats, status, fruit_stage)
    except FieldsizeError:
        pass


def failure_status(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return interrupt_status(exc)
    if isinstance(exc, FieldsizeError):
        return f"failed: {exc}"
    return f"failed: {type(exc).__name__}: {exc}"


def survey(
    input_spec: str,
    profile_name: str,
    out_dir: Path,
    on_frame: Callable[[FrameResult, SurveyStats], None] | None = None,
    on_start: Callable[[Source], None] | None = None,
    max_frames: int | None = None,
    rerun: bool | None = None,
    on_warning: Callable[[str], None] | None = None,
    overrides: Sequence[str] = (),
    overwrite: bool = False,
    handle_signals: bool | None = None,
    read_ahead: int = READ_AHEAD,
    workers: int | None = None,
) -> tuple[SurveyStats, SurveyOutputs]:
    """Run one survey. Raises FieldsizeError (after ending every output) when the run cannot finish.

    `overrides` are `PATH=VALUE` settings applied to the profile before it is validated (`--set`), recorded
    in the manifest as given. An `out_dir` holding a run is refused unless `overwrite`; with it, the
    earlier run's files are set aside once the input has opened, removed once this run has committed its
    first frame, and put back when it ends without one (`replacing`). An `out_dir` another survey is writing
    into is refused (fieldsize.run_lock).

    `handle_signals`: SIGINT, SIGTERM and SIGHUP stop the survey between two frames, its end is written as
    after Ctrl-C, and `Interrupted` (a KeyboardInterrupt naming the signal) is raised; a second signal exits
    at once (fieldsize.signals). By default in the main thread (where Python delivers signals: the CLI),
    with the previous handlers restored afterwards.

    `read_ahead`: how many frames a background thread reads ahead of measuring (fieldsize.read_ahead); 0
    reads each frame when the loop asks for it."""
    if handle_signals is None:
        handle_signals = threading.current_thread() is threading.main_thread()
    with SurveySignals() if handle_signals else contextlib.nullcontext() as signals:
        return _survey(input_spec, profile_name, out_dir, on_frame, on_start, max_frames, rerun, on_warning,
                       overrides, overwrite, signals, read_ahead, workers)


def _survey(
    input_spec: str,
    profile_name: str,
    out_dir: Path,
    on_frame: Callable[[FrameResult, SurveyStats], None] | None,
    on_start: Callable[[Source], None] | None,
    max_frames: int | None,
    rerun: bool | None,
    on_warning: Callable[[str], None] | None,
    overrides: Sequence[str],
    overwrite: bool,
    signals: SurveySignals | None,
    read_ahead: int,
    workers: int | None,
) -> tuple[SurveyStats, SurveyOutputs]:
    run_lock.check_free(out_dir)
    check_out_dir(out_dir, overwrite)
    limit_malloc_arenas()  # before the survey's threads start: flat memory over a long run
    prof, prof_path = profiles.load(profile_name, overrides)
    gate: GateResult | None = check_gate(prof.calibration, prof_path.parent) if prof.calibration else None
    detector, sampler, sizer = profiles.build_plugins(prof)
    tracker = profiles.build_tracker(prof)
    log_rerun = prof.recording.rerun if rerun is None else rerun
    outputs = prepare_out_dir(out_dir)
    if not log_rerun:
        outputs.recording = None
    if tracker is not None:
        outputs.fruits_csv = out_dir / "fruits.csv"
    calibration = gate.calibration if gate else None
    interruptible = signals.interruptible if signals is not None else contextlib.nullcontext

    def emit_warning(warning: str) -> None:
        outputs.warnings.append(warning)
        if on_warning is not None:
            on_warning(warning)
        else:
            logging.getLogger("fieldsize").warning("warning: %s", warning)

    if gate:
        for warning in gate.warnings:
            emit_warning(warning)
    mount = calibration.mount if calibration else None
    world = WorldFrame(mount) if mount is not None else None
    depth_check = DepthCheck(prof.depth_check) if prof.depth_check.enabled else None
    measuring = Measuring(detector, sampler, sizer, prof.mass, world, depth_check)
    fruit_stage = FruitStage(tracker, prof.fusion, world=world is not None) if tracker is not None else None
    stats = SurveyStats(workers=measuring_workers(workers, (detector, sampler, sizer)))
    with made_out_dir(out_dir), run_lock.hold(out_dir, emit_warning) as lock, open_source(input_spec) as source:
        if signals is not None:
            signals.on_exit_now(lambda signum: lock.release())
            signals.on_exit_now(lambda signum: remove_pending())
        check_out_dir(out_dir, overwrite)  # again, now that the folder is this survey's: a run may have ended in it
        for folder in leftovers(out_dir):
            emit_warning(f"{folder} holds the files of an earlier run, set aside by a survey into {out_dir} that was "
                         f"killed before its first frame: move them back into {out_dir} to restore that run, or remove it")
        measuring = check_depth_input(measuring, source, input_spec, emit_warning)

        def another_chain(chain: Measuring = measuring) -> Measuring:
            """The measuring chain again, with plugins of its own: one per measuring thread (plugins need not
            be thread-safe)."""
            detector, sampler, sizer = profiles.build_plugins(prof)
            return dataclasses.replace(chain, detector=detector, sampler=sampler, sizer=sizer)

        replace = replacing(out_dir, stats, emit_warning, signals) if overwrite else contextlib.nullcontext(_no_op)
        with replace as settle:

            def committed(result: FrameResult, stats: SurveyStats) -> None:
                settle()  # the first frame is on disk: an earlier run being replaced is removed now
                if on_frame is not None:
                    on_frame(result, stats)

            if on_start is not None:
                on_start(source)
            with interruptible():
                input_info = describe_input(input_spec)  # a large input takes a while to hash
            with contextlib.ExitStack() as stack:
                manifest = stack.enter_context(
                    ManifestWriter(
                        outputs.manifest,
                        profile=prof.model_dump(mode="json"),
                        profile_path=str(prof_path),
                        plugins={
                            kind: {
                                "name": plugin.plugin_name,
                                "version": plugin.plugin_version,
                                "options": profiles.resolved_options(plugin),
                            }
                            for kind, plugin in (("detector", detector), ("sampler", sampler), ("sizer", sizer), ("tracker", tracker))
                            if plugin is not None
                        },
                        input_path=input_spec,
                        source_info=source.info,
                        input_info=input_info,
                    )
                )
                if signals is not None:
                    guard = signals
                    guard.on_exit_now(lambda signum: manifest.stopped_at_once(_stopped_at_once(guard, signum)))
                manifest.update(profile_overrides=list(overrides))
                if gate:
                    manifest.update(calibration=gate.manifest_entry())
                sinks: list[Sink] = [stack.enter_context(CsvSink(outputs.detections_csv, world_columns=world is not None))]
                if outputs.fruits_csv is not None:
                    sinks.append(stack.enter_context(FruitsSink(outputs.fruits_csv, world_columns=world is not None)))
                if outputs.recording is not None:
                    sinks.append(stack.enter_context(RerunSink.from_options(outputs.recording, prof.recording)))
                sinks.append(manifest)  # last: the manifest counts the frames every other sink holds
                registration = RegistrationCheck(getattr(source, "raw_depth", None), emit_warning, stats=stats)
                try:
                    frames = corrected_frames(source, calibration.depth_correction if calibration else None)
                    frames = registration.watch(frames)
                    with ReadAhead(frames, read_ahead) if read_ahead else contextlib.nullcontext(frames) as ahead:
                        run(ahead, measuring, sinks, fruit_stage, source_timings=source.timings_ms, on_frame=committed,
                            max_frames=max_frames, stats=stats, interruptible=interruptible,
                            workers=stats.workers, make_measuring=another_chain)
                    registration.finish()
                    check_measured(stats, input_spec, getattr(source, "has_depth", True))
                except BaseException as exc:
                    end_quietly(sinks, stats, failure_status(exc), fruit_stage)
                    if signals is not None:
                        signals.end_written()
                    if not isinstance(exc, FieldsizeError) or stats.frames == 0 or isinstance(exc, EmptyInputError):
                        raise
                    raise type(exc)(f"{exc} ({stats.frames} frames measured before it are in {out_dir})") from exc
                end_survey(sinks, stats, "complete", fruit_stage)
                if signals is not None:
                    signals.end_written()
    return stats, outputs


def _no_op() -> None:
    pass


def _stopped_at_once(signals: SurveySignals, signum: int) -> str:
    first = Interrupted(signals.first if signals.first is not None else signum).status
    return f"{first}, then stopped at once by a second {signal_name(signum)} before the survey's end was written"
