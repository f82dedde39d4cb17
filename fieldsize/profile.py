"""Profiles: YAML files that choose and configure the plugins of a survey.

Validation has two phases: the profile's own shape (this module's models), then each plugin's options
against that plugin's `Config` (in `build_plugins`), so an error names its path, e.g.
`detector.options.min_area: Input should be greater than 0`. Where profiles are found: profile_files.

Paths in a profile (a plugin option typed as a path, such as a detector's `model` or `class_names_file`,
and `calibration.file`) have `~` and environment variables (`$VAR`, `${VAR}`) expanded, and a relative
path is taken from the folder of the profile file (its real folder, symlinks followed), not from the
current folder, so a profile works from wherever fieldsize runs. A path option must name an existing file
or folder; the error names the path as written and as resolved. A profile parsed from text without a
file (`parse`) takes relative paths from the current folder.
"""

from __future__ import annotations

import os
import types
import typing
from collections.abc import Sequence
from pathlib import Path, PurePath
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from fieldsize import registry
from fieldsize.calibrate.gate import CalibrationGate
from fieldsize.errors import ConfigError, PluginError, format_validation_error
from fieldsize.depth_check_options import DepthCheckOptions
from fieldsize.fusion_options import FusionOptions
from fieldsize.mass import MassModel
from fieldsize.yaml_load import YamlProblem, loads, read_text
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
    depth: bool = Field(True, description="Log depth images (lossless).")
    color_every: int = Field(2, ge=1, le=1000, description="Log the colour image on every Nth frame (boxes, sizes and the fruit table stay on every frame).")
    depth_every: int = Field(15, ge=1, le=1000, description="Log the depth image on every Nth frame (the viewer holds the last one in between).")
    depth_format: Literal["png", "raw"] = Field("png", description="Depth as a 16-bit PNG (lossless, about half the size of raw) or raw.")
    flush_every: int = Field(30, ge=1, le=1000, description="Write the recording to disk every N frames and at the end; a killed process (kill -9) loses at most the last N-1 frames of the recording.")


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
    _folder: Path | None = PrivateAttr(None)  # the profile file's folder, set by `load`: relative paths start there

    @property
    def folder(self) -> Path | None:
        """The folder relative paths in the profile are taken from (None: the current folder)."""
        return self._folder


def parse_override(text: str) -> tuple[str, Any]:
    """`detector.options.conf=0.3` -> ("detector.options.conf", 0.3): the value is read as YAML."""
    path, sep, value = text.partition("=")
    path = path.strip()
    if not sep or not path or "" in path.split("."):
        raise ConfigError(f"--set {text!r}: expected PATH=VALUE, e.g. detector.options.conf=0.3")
    try:
        return path, loads(value)
    except YamlProblem as exc:
        raise ConfigError(f"--set {path}: the value is not valid YAML ({exc})") from None


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Set each `PATH=VALUE` (dotted path into the profile's mapping); missing sections are created."""
    for text in overrides:
        path, value = parse_override(text)
        *parents, leaf = path.split(".")
        node = data
        for depth, key in enumerate(parents):
            child = node.get(key)
            if child is None:
                child = node[key] = {}
            elif not isinstance(child, dict):
                where = ".".join(parents[: depth + 1])
                raise ConfigError(f"{path}: {where} is a {type(child).__name__}, not a section with options")
            node = child
        node[leaf] = value
    return data


_SECTIONS = ("detector", "sampler", "sizer")  # what every profile has: a mapping with none is not one


def parse(
    text: str, source: str = "<profile>", default_name: str = "profile", overrides: Sequence[str] = ()
) -> Profile:
    """The profile in `text`, with `overrides` (`PATH=VALUE`, as `survey --set` gives them) applied
    before validation, so that an override is checked as the file is."""
    try:
        data = loads(text)
    except YamlProblem as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a profile must be a YAML mapping, got {type(data).__name__}")
    if not any(key in data for key in _SECTIONS):
        # Not a profile at all (a mistyped path): its keys are the file's text, so none is echoed.
        raise ConfigError(f"{source}: not a fieldsize profile (no {', '.join(_SECTIONS)} section)")
    if overrides:
        data = apply_overrides(data, overrides)
        source = f"{source} with --set"
    data.setdefault("name", default_name)
    try:
        return Profile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {format_validation_error('', exc)}") from None


def load(name_or_path: str, overrides: Sequence[str] = ()) -> tuple[Profile, Path]:
    path = resolve(name_or_path)
    text = read_text(path, ConfigError, "profile")
    prof = parse(text, source=str(path), default_name=path.stem, overrides=overrides)
    prof._folder = profile_folder(path)
    return prof, path


def profile_folder(path: Path) -> Path:
    """The folder a profile file's relative paths start from: its own, with symlinks followed (so that a
    profile reached through the ./profiles link takes paths from where it really is)."""
    return Path(os.path.abspath(path)).parent.resolve()


def expand_path(written: str | os.PathLike[str], base: Path | None) -> Path:
    """A path as a profile writes it, with ~ and environment variables expanded, relative to `base` (the
    profile's folder; None: the current folder), absolute."""
    path = Path(os.path.expanduser(os.path.expandvars(os.fspath(written))))
    if not path.is_absolute():
        path = (base if base is not None else Path.cwd()) / path
    return Path(os.path.normpath(path))  # '..' folded; the file itself is named as written (a link stays one)


def _is_path_type(annotation: Any) -> bool:
    """Whether an option's type is a path, or a path among alternatives (Path | None)."""
    if isinstance(annotation, type) and issubclass(annotation, PurePath):
        return True
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType) or origin is typing.Annotated:
        return any(_is_path_type(arg) for arg in typing.get_args(annotation))
    return False


def _is_path_list_type(annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if origin in (list, tuple):
        return any(_is_path_type(arg) for arg in typing.get_args(annotation) if arg is not Ellipsis)
    if origin in (typing.Union, types.UnionType):
        return any(_is_path_list_type(arg) for arg in typing.get_args(annotation))
    return False


def resolve_path_options(config_cls: Any, options: dict[str, Any], base: Path | None, where: str) -> dict[str, Any]:
    """`options` with every path-typed option expanded and made absolute against `base` (module doc).
    ConfigError, naming the path as written and as resolved, when one does not exist."""
    fields = getattr(config_cls, "model_fields", None)
    if not isinstance(fields, dict):
        return options
    out = dict(options)

    def resolved(key: str, written: Any) -> Any:
        if not isinstance(written, (str, os.PathLike)):
            return written  # not a path: the plugin's Config reports it
        path = expand_path(written, base)
        if not path.exists():
            origin = f"the profile's folder {base}" if base is not None else "the current folder"
            raise ConfigError(
                f"{where}.{key}: file not found: {os.fspath(written)} (resolved to {path}; a relative path is "
                f"taken from {origin})"
            )
        return str(path)

    for key, info in fields.items():
        names = [key] + ([info.alias] if getattr(info, "alias", None) else [])
        for name in names:
            if name not in out or out[name] is None:
                continue
            if _is_path_type(info.annotation):
                out[name] = resolved(name, out[name])
            elif _is_path_list_type(info.annotation) and isinstance(out[name], list):
                out[name] = [resolved(f"{name}[{i}]", v) for i, v in enumerate(out[name])]
    return out


def _load_plugin(kind: str, ref: PluginRef, where: str, base: Path | None) -> Any:
    def prepare(cls: type, options: dict[str, Any]) -> dict[str, Any]:
        return resolve_path_options(getattr(cls, "Config", None), options, base, where)

    return registry.load(kind, ref.name, ref.options, where, prepare=prepare)


def build_detector(profile: Profile) -> Any:
    """The profile's detector alone, configured as `build_plugins` configures it."""
    return _load_plugin("detectors", profile.detector, "detector.options", profile.folder)


def build_plugins(profile: Profile) -> tuple[Any, Any, Any]:
    """Phase two: load and configure the detector, sampler and sizer the profile names (path options
    taken from the profile's folder: the module doc)."""
    detector = build_detector(profile)
    sampler = _load_plugin("samplers", profile.sampler, "sampler.options", profile.folder)
    sizer = _load_plugin("sizers", profile.sizer, "sizer.options", profile.folder)
    return detector, sampler, sizer


def build_tracker(profile: Profile) -> Any:
    """The profile's tracker, or None when it tracks nothing."""
    if profile.tracker is None:
        return None
    return _load_plugin("trackers", profile.tracker, "tracker.options", profile.folder)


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
