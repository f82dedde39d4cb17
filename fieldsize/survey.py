"""A survey run: profile + input -> DIR/detections.csv, DIR/recording.rrd, DIR/manifest.json, and with a
tracker in the profile DIR/fruits.csv.

The stages: the source's frames, the measuring chain (fieldsize.pipeline.Measuring: detector, sampler,
sizer, mass model, world frame), the fruit stage (tracker, fragment joining, fusion), the sinks (write
only), and the survey's end (fieldsize.survey_end), which every sink sees however the survey ended.

Everything is written while frames are measured; when anything fails (a truncated recording, a full
disk, Ctrl-C) the outputs hold every finished frame and the manifest says how the run ended.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from fieldsize import profile as profiles
from fieldsize.calibrate.gate import GateResult, check_gate, corrected_frames
from fieldsize.depth_check import DepthCheck
from fieldsize.errors import FieldsizeError, SinkError, SourceError
from fieldsize.fruit_stage import FruitStage
from fieldsize.pipeline import Measuring, SurveyStats, run
from fieldsize.sinks import CsvSink, FruitsSink, ManifestWriter, RerunSink
from fieldsize.sources import open_source
from fieldsize.survey_end import end_survey
from fieldsize.types import FrameResult
from fieldsize.world import WorldFrame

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


def prepare_out_dir(out_dir: Path) -> SurveyOutputs:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SinkError(f"cannot create output folder {out_dir}: {exc.strerror}") from None
    return SurveyOutputs(out_dir, out_dir / "detections.csv", out_dir / "recording.rrd", out_dir / "manifest.json")


class EmptyInputError(SourceError):
    """The input played to the end but held nothing to measure (no frames, or no depth at all)."""


def check_measured(stats: SurveyStats, input_spec: str) -> None:
    if stats.frames == 0:
        raise EmptyInputError(f"{input_spec} holds no frames")
    if stats.empty_depth_frames == stats.frames:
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
        return "interrupted"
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
) -> tuple[SurveyStats, SurveyOutputs]:
    """Run one survey. Raises FieldsizeError (after ending every output) when the run cannot finish."""
    prof, prof_path = profiles.load(profile_name)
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
    if gate:
        outputs.warnings = list(gate.warnings)
        for warning in gate.warnings:
            if on_warning is not None:
                on_warning(warning)
            else:
                logging.getLogger("fieldsize").warning("warning: %s", warning)
    mount = calibration.mount if calibration else None
    world = WorldFrame(mount) if mount is not None else None
    depth_check = DepthCheck(prof.depth_check) if prof.depth_check.enabled else None
    measuring = Measuring(detector, sampler, sizer, prof.mass, world, depth_check)
    fruit_stage = FruitStage(tracker, prof.fusion, world=world is not None) if tracker is not None else None
    stats = SurveyStats()
    with open_source(input_spec) as source:
        if on_start is not None:
            on_start(source)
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
                )
            )
            if gate:
                manifest.update(calibration=gate.manifest_entry())
            sinks: list[Sink] = [stack.enter_context(CsvSink(outputs.detections_csv, world_columns=world is not None))]
            if outputs.fruits_csv is not None:
                sinks.append(stack.enter_context(FruitsSink(outputs.fruits_csv, world_columns=world is not None)))
            if outputs.recording is not None:
                sinks.append(stack.enter_context(
                    RerunSink(outputs.recording, jpeg_quality=prof.recording.jpeg_quality, log_depth=prof.recording.depth)
                ))
            sinks.append(manifest)
            try:
                frames = corrected_frames(source, calibration.depth_correction if calibration else None)
                run(frames, measuring, sinks, fruit_stage, source_timings=source.timings_ms, on_frame=on_frame,
                    max_frames=max_frames, stats=stats)
                check_measured(stats, input_spec)
            except BaseException as exc:
                end_quietly(sinks, stats, failure_status(exc), fruit_stage)
                if not isinstance(exc, FieldsizeError) or stats.frames == 0 or isinstance(exc, EmptyInputError):
                    raise
                raise type(exc)(f"{exc} ({stats.frames} frames measured before it are in {out_dir})") from exc
            end_survey(sinks, stats, "complete", fruit_stage)
    return stats, outputs
