"""Folder input for cameras other than RealSense (Kinect v2, Kinect v1, ...): image pairs plus camera.yaml.

Layout (one of two; subfolders win when both are present):

    survey/
      camera.yaml
      color/000000.png   depth/000000.png     # paired by file stem, in stem order (frame2 before frame10)
      color/000001.png   depth/000001.png

    survey/
      camera.yaml
      000000_color.jpg   000000_depth.npy     # or: <stem>_color.<ext> next to <stem>_depth.<ext>

Colour is PNG or JPEG (any channel count; read as RGB). Depth is a 16-bit PNG or a 2-D `.npy` of
depth units (millimetres unless `depth_scale` says otherwise); 0 means no depth.

camera.yaml:

    color: {width: 1920, height: 1080, fx: 1060.0, fy: 1060.0, cx: 960.0, cy: 540.0,
            coeffs: [0, 0, 0, 0, 0]}            # optional Brown-Conrady k1 k2 p1 p2 k3
    depth: {width: 512, height: 424, fx: 365.0, fy: 365.0, cx: 256.0, cy: 212.0}
    depth_scale: 0.001                          # metres per depth unit (default 0.001: millimetres)
    depth_to_color:                             # p_color = R p_depth + t (default: identity)
      rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
      translation: [0.052, 0.0, 0.0]            # metres
    depth_registered: false                     # true: depth is already in the colour camera
    mirror: false                               # true: images are mirrored (Kinect v2) and get flipped
    fps: 30                                     # timestamps = index / fps (default 30) ...
    timestamps: timestamps.txt                  # ... or one time in seconds per line, in frame order

The intrinsics describe the images after un-mirroring. Depth is registered to colour with
`fieldsize.geometry.register_depth` unless it is already registered (`depth_registered: true`, or
`depth` omitted, or identical intrinsics and an identity extrinsic).
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fieldsize.errors import SourceError
from fieldsize.geometry import register_depth
from fieldsize.errors import format_validation_error
from fieldsize.sources.base import Source, SourceOptions
from fieldsize.types import CameraIntrinsics, Extrinsics, Frame

CAMERA_FILE = "camera.yaml"
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".png", ".npy")
DEFAULT_FPS = 30.0

PositiveFloat = Annotated[float, Field(gt=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class IntrinsicsConfig(_Strict):
    width: Annotated[int, Field(gt=0)]
    height: Annotated[int, Field(gt=0)]
    fx: PositiveFloat
    fy: PositiveFloat
    cx: float
    cy: float
    coeffs: Annotated[list[float], Field(min_length=5, max_length=5)] = [0.0] * 5

    def to_intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy, tuple(self.coeffs))


Row3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class ExtrinsicsConfig(_Strict):
    rotation: Annotated[list[Row3], Field(min_length=3, max_length=3)] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    translation: Row3 = [0.0, 0.0, 0.0]


class CameraConfig(_Strict):
    color: IntrinsicsConfig
    depth: IntrinsicsConfig | None = None
    depth_scale: PositiveFloat = 0.001
    depth_to_color: ExtrinsicsConfig = ExtrinsicsConfig()
    depth_registered: bool = False
    mirror: bool = False
    fps: PositiveFloat | None = None
    timestamps: str | None = None


def _load_camera(folder: Path) -> CameraConfig:
    path = folder / CAMERA_FILE
    if not path.is_file():
        raise SourceError(f"no {CAMERA_FILE} in {folder} (it gives the cameras' intrinsics; see docs/folder-input.md)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" (line {where.line + 1})" if where is not None else ""
        raise SourceError(f"{path} is not valid YAML{line}") from None
    if not isinstance(data, dict):
        raise SourceError(f"{path}: expected a mapping with 'color', 'depth', 'depth_scale'...")
    try:
        return CameraConfig.model_validate(data)
    except ValidationError as exc:
        raise SourceError(format_validation_error(str(path), exc)) from None


def _by_stem(files: list[Path], suffixes: tuple[str, ...], strip: str = "") -> dict[str, Path]:
    found: dict[str, Path] = {}
    for f in files:
        if not f.is_file() or f.suffix.lower() not in suffixes or not f.stem.endswith(strip):
            continue
        stem = f.stem[: len(f.stem) - len(strip)]
        if stem in found:
            raise SourceError(f"two files for frame '{stem}': {found[stem].name} and {f.name}")
        found[stem] = f
    return found


def _natural_key(stem: str) -> list[tuple[int, int | str]]:
    """Sort key comparing digit runs as numbers, so frame2 comes before frame10."""
    return [(0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", stem) if part]


def _find_pairs(folder: Path) -> tuple[str, list[tuple[Path, Path]]]:
    """(layout name, [(colour, depth)] in sorted stem order)."""
    if (folder / "color").is_dir() and (folder / "depth").is_dir():
        layout = "color/ and depth/ subfolders"
        colors = _by_stem(sorted((folder / "color").iterdir()), COLOR_SUFFIXES)
        depths = _by_stem(sorted((folder / "depth").iterdir()), DEPTH_SUFFIXES)
    else:
        layout = "<stem>_color / <stem>_depth files"
        files = sorted(folder.iterdir())
        colors = _by_stem(files, COLOR_SUFFIXES, "_color")
        depths = _by_stem(files, DEPTH_SUFFIXES, "_depth")
    if not colors and not depths:
        raise SourceError(
            f"no frames in {folder}: expected color/NAME.png with depth/NAME.png, or NAME_color.png with NAME_depth.png"
        )
    unpaired_color = sorted(set(colors) - set(depths))
    unpaired_depth = sorted(set(depths) - set(colors))
    if unpaired_color or unpaired_depth:
        parts = []
        if unpaired_color:
            parts.append(f"{len(unpaired_color)} colour images without depth ({', '.join(unpaired_color[:3])})")
        if unpaired_depth:
            parts.append(f"{len(unpaired_depth)} depth images without colour ({', '.join(unpaired_depth[:3])})")
        raise SourceError(f"mismatched pairs in {folder}: {'; '.join(parts)}")
    return layout, [(colors[s], depths[s]) for s in sorted(colors, key=_natural_key)]


def _read_color(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SourceError(f"cannot read colour image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _read_depth(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise SourceError(f"cannot read depth array {path}: {exc}") from None
        if raw.ndim != 2 or not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
            raise SourceError(f"depth array {path} must be 2-D numbers, got {raw.dtype} {raw.shape}")
        values = np.nan_to_num(raw.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        if values.min(initial=0) < 0 or values.max(initial=0) > 65535:
            raise SourceError(f"depth array {path} has values outside 0..65535 depth units")
        return np.round(values).astype(np.uint16)
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise SourceError(f"cannot read depth image {path}")
    if depth.dtype != np.uint16 or depth.ndim != 2:
        channels = 1 if depth.ndim == 2 else depth.shape[2]
        raise SourceError(f"depth image {path} must be a 1-channel 16-bit PNG, got {depth.dtype} x{channels}")
    return depth


def _check_size(path: Path, image: np.ndarray, intr: CameraIntrinsics, what: str) -> None:
    h, w = image.shape[:2]
    if (w, h) != (intr.width, intr.height):
        raise SourceError(f"{path} is {w}x{h} but {what} is {intr.width}x{intr.height} in {CAMERA_FILE}")


def _read_timestamps(path: Path, count: int) -> list[float]:
    if not path.is_file():
        raise SourceError(f"timestamps file not found: {path}")
    try:
        values = [float(line) for line in path.read_text(encoding="utf-8").split() if line]
    except ValueError as exc:
        raise SourceError(f"{path}: every line must be a time in seconds ({exc})") from None
    if len(values) != count:
        raise SourceError(f"{path} holds {len(values)} timestamps for {count} frames")
    return values


class FolderSource(Source):
    """Frames from a folder of colour/depth image pairs described by camera.yaml (see the module doc)."""

    kind = "folder"
    accepts_description = f"a folder of frames with {CAMERA_FILE}"
    replayable = True

    @classmethod
    def accepts(cls, spec: str) -> bool:
        return (Path(spec).expanduser() / CAMERA_FILE).is_file()

    @classmethod
    def from_spec(cls, spec: str, config: SourceOptions) -> FolderSource:
        return cls(Path(spec).expanduser())

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        if not self.path.is_dir():
            raise SourceError(f"frame folder not found: {self.path}")
        cam = _load_camera(self.path)
        self.layout, self.pairs = _find_pairs(self.path)
        self.color_intrinsics = cam.color.to_intrinsics()
        try:
            rotation = np.array(cam.depth_to_color.rotation, dtype=np.float64)
            self.depth_to_color = Extrinsics(rotation, np.array(cam.depth_to_color.translation))
        except ValueError as exc:
            raise SourceError(f"{self.path / CAMERA_FILE}: depth_to_color: {exc}") from None
        self.depth_intrinsics = cam.depth.to_intrinsics() if cam.depth is not None else self.color_intrinsics
        self.depth_scale = cam.depth_scale
        self.mirror = cam.mirror
        self.registered = (
            cam.depth_registered
            or cam.depth is None
            or (
                self.depth_intrinsics == self.color_intrinsics
                and np.allclose(self.depth_to_color.rotation, np.eye(3))
                and not self.depth_to_color.translation.any()
            )
        )
        if cam.timestamps is not None:
            self.timestamps = _read_timestamps(self.path / cam.timestamps, len(self.pairs))
            timing = cam.timestamps
        else:
            fps = cam.fps or DEFAULT_FPS
            self.timestamps = [i / fps for i in range(len(self.pairs))]
            timing = f"{fps:g} fps" + ("" if cam.fps else " (default)")
        self.info.update(
            path=str(self.path),
            layout=self.layout,
            frames=len(self.pairs),
            color_intrinsics=self.color_intrinsics.to_dict(),
            depth_intrinsics=self.depth_intrinsics.to_dict(),
            depth_to_color=self.depth_to_color.to_dict(),
            depth_scale=self.depth_scale,
            depth_registered=self.registered,
            mirror=self.mirror,
            timestamps=timing,
        )

    def read(self, index: int) -> Frame:
        """Frame `index` (0-based, sorted stem order)."""
        color_path, depth_path = self.pairs[index]
        t0 = time.perf_counter()
        color = _read_color(color_path)
        depth = _read_depth(depth_path)
        _check_size(color_path, color, self.color_intrinsics, "the colour camera")
        if self.registered:
            _check_size(depth_path, depth, self.color_intrinsics, "the colour camera (depth is registered)")
        else:
            _check_size(depth_path, depth, self.depth_intrinsics, "the depth camera")
        if self.mirror:
            color = np.ascontiguousarray(color[:, ::-1])
            depth = np.ascontiguousarray(depth[:, ::-1])
        t1 = time.perf_counter()
        if not self.registered:
            depth = register_depth(
                depth, self.depth_intrinsics, self.color_intrinsics, self.depth_to_color, self.depth_scale
            )
        t2 = time.perf_counter()
        self._add_time("decode", (t1 - t0) * 1000.0)
        self._add_time("align", (t2 - t1) * 1000.0)
        return Frame(
            index=index,
            timestamp_s=self.timestamps[index],
            color=color,
            depth=depth,
            depth_scale=self.depth_scale,
            intrinsics=self.color_intrinsics,
            depth_intrinsics=self.depth_intrinsics,
            depth_to_color=self.depth_to_color,
            name=color_path.stem,
        )

    def frames(self) -> Iterator[Frame]:
        for index in range(len(self.pairs)):
            yield self.read(index)
