"""Profiles: YAML files that choose and configure the plugins of a survey.

Validation has two phases: the profile's own shape (this module's models), then each plugin's options
against that plugin's `Config` (in `build_plugins`), so an error names its path, e.g.
`detector.options.min_area: Input should be greater than 0`. Where profiles are found: profile_files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fieldsize import registry
from fieldsize.calibrate.gate import CalibrationGate
from fieldsize.errors import ConfigError, PluginError, format_validation_error
from fieldsize.depth_check_options import DepthCheckOptions
from fieldsize.fusion_options import FusionOptions
from fieldsize.mass import MassModel
from fieldsize.profile_files import (  # re-exported: callers look a profile up here
    DEFAULT_PROFILE as DEFAULT_PROFILE,
    PROFILE_PATH_ENV as PROFILE_PATH_ENV,
    available as available,
    resolve as resolve,
)


class PluginRef(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(description="Installed plugin name (see `fieldsize plugins list`).")
    options: dict[str, Any] = Field(default_factory=dict, description="Options checked by the plugin's Config.")


class RecordingOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    rerun: bool = Field(True, description="Write DIR/recording.rrd.")
    jpeg_quality: int = Field(85, ge=10, le=100, description="JPEG quality of colour frames in the recording.")
    depth: bool = Field(True, description="Log depth images (raw, lossless).")


GradeAxis = Literal["width", "height", "max", "mean", "mass"]


class GradeClass(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, description="Name of the grade or tray size, e.g. 'large' or '14'.")
    max_mm: float | None = Field(None, gt=0, description="Upper bound (exclusive) in mm; the last class has none.")
    max_g: float | None = Field(None, gt=0, description="Upper bound (exclusive) in g, for a scheme on the mass axis.")


class GradeScheme(BaseModel):
    """Size classes in ascending order: a fruit belongs to the first class whose upper bound exceeds its size."""

    model_config = ConfigDict(extra="forbid")
    axis: GradeAxis = Field("width", description="What is graded: width, height, max or mean of the two (mm), or mass (g).")
    description: str = Field("", description="Where the scheme comes from.")
    classes: list[GradeClass] = Field(min_length=1, description="The classes, smallest first; the last is open-ended.")

    @model_validator(mode="after")
    def _ascending_bounds(self) -> GradeScheme:
        unit = "max_g" if self.axis == "mass" else "max_mm"
        other = "max_mm" if unit == "max_g" else "max_g"
        if any(getattr(c, other) is not None for c in self.classes):
            raise ValueError(f"classes on the {self.axis} axis take {unit}, not {other}")
        bounds = [getattr(c, unit) for c in self.classes]
        if None in bounds[:-1]:
            raise ValueError(f"only the last class may have no {unit}")
        finite = [b for b in bounds if b is not None]
        if any(b >= a for a, b in zip(finite[1:], finite)):
            raise ValueError(f"{unit} must increase from class to class")
        if len({c.name for c in self.classes}) != len(self.classes):
            raise ValueError("class names must be unique")
        return self


class Profile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(description="Profile name, usually the file's stem.")
    description: str = Field("", description="What crop and camera the profile is for.")
    detector: PluginRef
    sampler: PluginRef
    sizer: PluginRef
    mass: MassModel | None = Field(None, description="Allometric mass model; adds the mass_g column.")
    recording: RecordingOptions = Field(default_factory=RecordingOptions)
    calibration: CalibrationGate | None = Field(None, description="Calibration file the survey depends on.")
    tracker: PluginRef | None = Field(
        None, description="Tracker that follows fruit across frames (adds track_id and fruits.csv); none: no tracking."
    )
    fusion: FusionOptions = Field(default_factory=FusionOptions, description="How a track's sightings become one fruit.")
    depth_check: DepthCheckOptions = Field(
        default_factory=DepthCheckOptions,
        description="Whether each detection is a fruit at all, from depth: a body in front of its surroundings, "
        "within the working distance, of a plausible size.",
    )
    grades: dict[str, GradeScheme] = Field(
        default_factory=dict, description="Named size-class schemes for `fieldsize export`; the first is the default."
    )


def parse(text: str, source: str = "<profile>", default_name: str = "profile") -> Profile:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{source}: malformed YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a profile must be a YAML mapping, got {type(data).__name__}")
    data.setdefault("name", default_name)
    try:
        return Profile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {format_validation_error('', exc)}") from None


def load(name_or_path: str) -> tuple[Profile, Path]:
    path = resolve(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read profile {path}: {exc.strerror}") from None
    return parse(text, source=str(path), default_name=path.stem), path


def build_plugins(profile: Profile) -> tuple[Any, Any, Any]:
    """Phase two: load and configure the detector, sampler and sizer the profile names."""
    detector = registry.load("detectors", profile.detector.name, profile.detector.options, "detector.options")
    sampler = registry.load("samplers", profile.sampler.name, profile.sampler.options, "sampler.options")
    sizer = registry.load("sizers", profile.sizer.name, profile.sizer.options, "sizer.options")
    return detector, sampler, sizer


def build_tracker(profile: Profile) -> Any:
    """The profile's tracker, or None when it tracks nothing."""
    if profile.tracker is None:
        return None
    return registry.load("trackers", profile.tracker.name, profile.tracker.options, "tracker.options")


def check(name_or_path: str) -> tuple[Profile, Path]:
    """Both phases of validation without a survey: the profile's shape, then every plugin it names loaded
    with its options. A plugin's error is prefixed with the profile file, as a shape error is."""
    prof, path = load(name_or_path)
    try:
        build_plugins(prof)
        build_tracker(prof)
    except (ConfigError, PluginError) as exc:
        raise type(exc)(f"{path}: {exc}") from None
    return prof, path


def resolved_options(plugin: Any) -> dict[str, Any]:
    """The plugin's options with defaults filled in, as recorded in a run's manifest."""
    config = getattr(plugin, "config", None)
    return config.model_dump(mode="json") if isinstance(config, BaseModel) else {}
