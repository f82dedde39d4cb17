"""The calibration file a profile names: depth correction, mount transform and the checks' statuses.

YAML (or JSON when the name ends in .json), validated with pydantic on load; errors are one line.
`created` is when a check last wrote the file: the survey's gate measures the calibration's age from it.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError


from fieldsize.errors import ConfigError, SinkError, format_validation_error
from fieldsize.yaml_load import YamlProblem, loads, read_text

FORMAT_VERSION = 1
CheckStatus = Literal["pass", "warn", "fail", "info"]


class DepthCorrection(BaseModel):
    """z' = scale * z + offset_mm, z the measured depth in mm."""

    model_config = ConfigDict(extra="forbid")
    scale: float = Field(1.0, gt=0.5, lt=2.0)
    offset_mm: float = 0.0

    @property
    def is_identity(self) -> bool:
        return self.scale == 1.0 and self.offset_mm == 0.0


class MountTransform(BaseModel):
    """Camera-to-world: p_world = rotation @ p_camera + translation_mm (mm).

    World frame: origin on the ground below the camera, Y up, Z forward (horizontal), X right, as in seed
    000 eq. 10 (Y = height - y_camera for a level camera); with Y up and Z forward this frame is
    left-handed, so `rotation` has determinant -1. Pitch is the optical axis's angle above the horizon
    (negative: looking down); roll is the camera x axis's angle below the horizon (the sign of
    fieldsize.synth.MountPose's roll).
    """

    model_config = ConfigDict(extra="forbid")
    height_mm: float = Field(gt=0)
    pitch_deg: float
    roll_deg: float
    rotation: list[float] = Field(min_length=9, max_length=9, description="3x3, row-major")
    translation_mm: list[float] = Field(min_length=3, max_length=3)

    def apply(self, points_mm: np.ndarray) -> np.ndarray:
        """(N, 3) colour-camera points (mm) -> world points (mm)."""
        rotation = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        return np.asarray(points_mm, dtype=np.float64) @ rotation.T + np.asarray(self.translation_mm)


class Calibration(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format_version: Literal[1] = FORMAT_VERSION
    created: datetime = Field(default_factory=lambda: datetime.now(timezone.utc).replace(microsecond=0))
    camera: dict[str, str] = Field(default_factory=dict, description="name and serial when known")
    depth_correction: DepthCorrection | None = None
    mount: MountTransform | None = None
    checks: dict[str, CheckStatus] = Field(default_factory=dict, description="check name -> its last status")

    @property
    def failed_checks(self) -> list[str]:
        return [name for name, status in self.checks.items() if status == "fail"]


def load_calibration(path: str | Path) -> Calibration:
    path = Path(path)
    text = read_text(path, ConfigError, "calibration file")
    try:
        data = _json(text) if path.suffix.lower() == ".json" else loads(text)
    except YamlProblem as exc:
        raise ConfigError(f"{path}: malformed calibration file: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a calibration file must be a mapping, got {type(data).__name__}")
    if data and not set(data) & set(Calibration.model_fields):
        # Not a calibration file at all: its keys are the file's text, so none is echoed.
        raise ConfigError(f"{path}: not a fieldsize calibration file (none of {', '.join(Calibration.model_fields)})")
    try:
        calibration = Calibration.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {format_validation_error('', exc)}") from None
    if calibration.created.tzinfo is None:
        calibration = calibration.model_copy(update={"created": calibration.created.replace(tzinfo=timezone.utc)})
    return calibration


def _json(text: str) -> Any:
    """A JSON document; YamlProblem (the loaders' one-line error) when it is not one, or nests too deep."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise YamlProblem(f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", exc.lineno) from None
    except RecursionError:
        raise YamlProblem("nested too deep") from None


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise YamlProblem("a key is given twice")
        out[key] = value
    return out


def save_calibration(calibration: Calibration, path: str | Path) -> None:
    path = Path(path)
    data = calibration.model_dump(mode="json")
    text = json.dumps(data, indent=2) + "\n" if path.suffix.lower() == ".json" else yaml.safe_dump(data, sort_keys=False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise SinkError(f"cannot write calibration file {path}: {exc.strerror or exc}") from None


def update_calibration(path: str | Path, check: str, status: CheckStatus, camera: dict[str, Any] | None = None,
                       **fields: Any) -> Calibration:
    """Merge one check's result into the file (created anew when absent) and stamp it with the time now."""
    path = Path(path)
    current = load_calibration(path) if path.exists() else Calibration()
    known_camera = {k: str(v) for k, v in (camera or {}).items() if v}
    merged = {
        **current.model_dump(mode="json"),
        **fields,
        "created": datetime.now(timezone.utc).replace(microsecond=0),
        "camera": {**current.camera, **known_camera},
        "checks": {**current.checks, check: status},
    }
    updated = Calibration.model_validate(merged)
    save_calibration(updated, path)
    return updated
