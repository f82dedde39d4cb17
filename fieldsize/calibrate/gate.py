"""The survey's calibration gate: load the file a profile names, judge it, and apply its depth correction.

A missing file, a failed check or a file older than `max_age_days` is a problem: with `on_problem: warn`
the survey goes on and reports one line per problem; with `refuse` it stops with a CalibrationError.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fieldsize.calibrate.calibration_file import (
    Calibration,
    DepthCorrection,
    load_calibration,
)
from fieldsize.errors import ConfigError, FieldsizeError
from fieldsize.types import Frame


class CalibrationError(FieldsizeError):
    """The profile's calibration is missing, failed or too old and the profile refuses to survey without it."""


class CalibrationGate(BaseModel):
    """The profile's `calibration:` section."""

    model_config = ConfigDict(extra="forbid")
    file: str = Field(description="Calibration file (YAML/JSON); a relative path is relative to the profile file.")
    max_age_days: float = Field(30.0, gt=0, description="Older calibrations are a problem.")
    on_problem: Literal["warn", "refuse"] = Field("warn", description="warn and go on, or refuse to survey.")


@dataclass
class GateResult:
    calibration: Calibration | None
    path: Path
    sha256: str | None
    warnings: list[str] = field(default_factory=list)

    def manifest_entry(self) -> dict[str, Any]:
        cal = self.calibration
        return {
            "path": str(self.path),
            "sha256": self.sha256,
            "created": cal.created.isoformat() if cal else None,
            "depth_correction": cal.depth_correction.model_dump() if cal and cal.depth_correction else None,
            "mount": cal.mount.model_dump() if cal and cal.mount else None,
            "checks": dict(cal.checks) if cal else None,
            "problems": list(self.warnings),
        }


def check_gate(gate: CalibrationGate, profile_dir: Path, now: datetime | None = None) -> GateResult:
    """Load and judge the calibration; raises CalibrationError on a problem when the gate refuses."""
    path = Path(os.path.expanduser(os.path.expandvars(gate.file)))  # ~ and $VARS expanded
    relative = not path.is_absolute()
    if relative:
        path = profile_dir.resolve() / path  # the profile's real folder, as for its other paths
    problems: list[str] = []
    calibration: Calibration | None = None
    sha256: str | None = None
    if not path.is_file():
        written = "" if str(path) == gate.file else f" (written {gate.file}" + (
            f", relative to the profile's folder {profile_dir.resolve()})" if relative else ")"
        )
        problems.append(f"calibration file not found: {path}{written}")
    else:
        try:
            calibration = load_calibration(path)
            sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        except (ConfigError, OSError) as exc:
            problems.append(f"calibration file unusable: {exc}")
    if calibration is not None:
        if calibration.failed_checks:
            problems.append(f"calibration {path} records failed checks: {', '.join(calibration.failed_checks)}")
        age_days = ((now or datetime.now(timezone.utc)) - calibration.created).total_seconds() / 86400.0
        if age_days > gate.max_age_days:
            problems.append(f"calibration {path} is {age_days:.0f} days old (the profile allows {gate.max_age_days:g})")
    if problems and gate.on_problem == "refuse":
        raise CalibrationError(f"{problems[0]}; the profile refuses to survey (calibration.on_problem: refuse)")
    return GateResult(calibration, path, sha256, problems)


def correct_depth(frame: Frame, correction: DepthCorrection) -> Frame:
    """The frame with depth' = scale * depth + offset in raw units (uint16, zeros kept as no depth)."""
    offset_units = correction.offset_mm / frame.depth_mm_per_unit
    corrected = frame.depth.astype(np.float32) * np.float32(correction.scale) + np.float32(offset_units)
    depth = np.where(frame.depth > 0, np.clip(np.rint(corrected), 1, 65535), 0).astype(np.uint16)
    return replace(frame, depth=depth)


def corrected_frames(frames: Iterable[Frame], correction: DepthCorrection | None) -> Iterable[Frame]:
    """`frames` unchanged when there is nothing to correct, else each frame corrected as it is read."""
    if correction is None or correction.is_identity:
        return frames

    def generator() -> Iterator[Frame]:
        for frame in frames:
            yield correct_depth(frame, correction)

    return generator()
