"""Folder input for cameras other than RealSense (Kinect v2, Kinect v1, phones, ...): images plus camera.yaml.

Layout (subfolders win when both are present):

    survey/
      camera.yaml
      color/000000.png   depth/000000.png     # paired by file stem, in stem order (frame2 before frame10)
      color/000001.png   depth/000001.png

    survey/
      camera.yaml
      000000_color.jpg   000000_depth.npy     # or: <stem>_color.<ext> next to <stem>_depth.<ext>

Colour is PNG or JPEG (any channel count; read as RGB). Depth is a 16-bit PNG or a 2-D `.npy` of
depth units (millimetres unless `depth_scale` says otherwise); 0 means no depth.

Colour only (no depth at all, e.g. phone photos): `color/` without `depth/`, `<stem>_color.<ext>` files
without any `_depth` file, or plain images (`IMG_0001.jpg`) beside camera.yaml. A single image file is an
input too (`fieldsize survey photo.jpg`), with camera.yaml beside it (or in the folder above when the image
is in `color/`). Frames then carry all-zero depth, and the survey refuses the input unless the profile's
sampler needs no depth (its `needs_depth` is False, e.g. known-size). Some frames with depth and others
without is refused as mismatched pairs.

Image sizes may differ from camera.yaml's and from each other: each image gets camera.yaml's intrinsics
scaled to its size (fx and cx by the width ratio, fy and cy by the height ratio, pixel centres at integer
coordinates: c' = (c + 0.5) * s - 0.5). An image whose aspect ratio differs from camera.yaml's by more than
1% is refused, since scaling cannot give its intrinsics; give those in `per_image` instead.

A JPEG's (or PNG's) EXIF Orientation is honoured: the image is turned upright and its intrinsics with it.
camera.yaml may describe the images as stored (sensor orientation: the intrinsics are rotated with the
image) or as shown upright (used as they are); the one whose aspect ratio matches the upright image's is
taken, the stored orientation when both do. `per_image` intrinsics always describe the upright image.

camera.yaml:

    color: {width: 1920, height: 1080, fx: 1060.0, fy: 1060.0, cx: 960.0, cy: 540.0,
            coeffs: [0, 0, 0, 0, 0]}            # optional Brown-Conrady k1 k2 p1 p2 k3
    depth: {width: 512, height: 424, fx: 365.0, fy: 365.0, cx: 256.0, cy: 212.0}
    depth_scale: 0.001                          # metres per depth unit (default 0.001: millimetres); refused
                                                # when it puts the scene's median depth outside 0.05-20 m
    depth_to_color:                             # p_color = R p_depth + t (default: identity)
      rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
      translation: [0.052, 0.0, 0.0]            # metres
    # color_to_depth: {rotation: ..., translation: ...}   # or its inverse, p_depth = R p_color + t (not both)
    depth_registered: false                     # true: depth is already in the colour camera
    mirror: false                               # true: images are mirrored (Kinect v2) and get flipped
    fps: 30                                     # timestamps = index / fps (default 30) ...
    timestamps: timestamps.txt                  # ... or one time in seconds per line, in frame order,
                                                # finite and increasing
    per_image:                                  # optional: a colour image's own intrinsics, by file stem
      IMG_0002: {width: 3024, height: 4032, fx: 2990.0, fy: 2990.0, cx: 1512.0, cy: 2016.0}

The intrinsics describe the images after un-mirroring. Depth is registered to colour with
`fieldsize.geometry.register_depth` unless it is already registered (`depth_registered: true`, or
`depth` omitted, or identical intrinsics and an identity extrinsic).
"""

from __future__ import annotations

import re
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fieldsize.errors import SourceError, format_validation_error
from fieldsize.lazy import lazy_module
from fieldsize.sources.base import Source, SourceOptions
from fieldsize.types import CameraIntrinsics, Extrinsics, Frame

if TYPE_CHECKING:
    import cv2
    import numpy as np

    from fieldsize import geometry, yaml_load
else:  # loaded on first use: resolving an input (accepts) must not load them
    cv2 = lazy_module("cv2", globals(), "cv2")
    np = lazy_module("numpy", globals(), "np")
    geometry = lazy_module("fieldsize.geometry", globals(), "geometry")
    yaml_load = lazy_module("fieldsize.yaml_load", globals(), "yaml_load")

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
    depth_to_color: ExtrinsicsConfig | None = None
    color_to_depth: ExtrinsicsConfig | None = None
    depth_registered: bool = False
    mirror: bool = False
    fps: PositiveFloat | None = None
    timestamps: str | None = None
    per_image: dict[str, IntrinsicsConfig] = {}


def _extrinsics(cam: CameraConfig, path: Path) -> Extrinsics:
    """depth_to_color from either of camera.yaml's names for it (identity when neither is given)."""
    if cam.depth_to_color is not None and cam.color_to_depth is not None:
        raise SourceError(f"{path}: give depth_to_color or color_to_depth, not both (one is the other's inverse)")
    given, name = (cam.color_to_depth, "color_to_depth") if cam.color_to_depth is not None else (cam.depth_to_color, "depth_to_color")
    if given is None:
        return Extrinsics.identity()
    try:
        extr = Extrinsics(np.array(given.rotation, dtype=np.float64), np.array(given.translation, dtype=np.float64))
    except ValueError as exc:
        raise SourceError(f"{path}: {name}: {exc}") from None
    return extr.inverse() if name == "color_to_depth" else extr


def _load_camera(folder: Path) -> CameraConfig:
    path = folder / CAMERA_FILE
    if not path.is_file():
        raise SourceError(f"no {CAMERA_FILE} in {folder} (it gives the cameras' intrinsics; see docs/folder-input.md)")
    try:
        data = yaml_load.loads(yaml_load.read_text(path, SourceError, CAMERA_FILE))
    except yaml_load.YamlProblem as exc:
        line = f" (line {exc.line})" if exc.line is not None else ""
        raise SourceError(f"{path} is not valid YAML{line}: {exc}") from None
    if not isinstance(data, dict):
        raise SourceError(f"{path}: expected a mapping with 'color', 'depth', 'depth_scale'...")
    if "color" not in data:
        # Not a camera description at all: its keys are the file's text, so none is echoed.
        raise SourceError(f"{path}: not a {CAMERA_FILE} (no 'color' section with the colour camera's intrinsics)")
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


def _find_pairs(folder: Path) -> tuple[str, list[tuple[Path, Path | None]]]:
    """(layout name, [(colour, depth or None)] in sorted stem order); depth is None in every pair or none."""
    if (folder / "color").is_dir():
        has_depth = (folder / "depth").is_dir()
        layout = "color/ and depth/ subfolders" if has_depth else "color/ subfolder (no depth)"
        colors = _by_stem(sorted((folder / "color").iterdir()), COLOR_SUFFIXES)
        depths = _by_stem(sorted((folder / "depth").iterdir()), DEPTH_SUFFIXES) if has_depth else {}
    else:
        layout = "<stem>_color / <stem>_depth files"
        files = sorted(folder.iterdir())
        colors = _by_stem(files, COLOR_SUFFIXES, "_color")
        depths = _by_stem(files, DEPTH_SUFFIXES, "_depth")
        if not colors and not depths:
            layout = "image files (no depth)"
            colors = _by_stem(files, COLOR_SUFFIXES)
        elif not depths:
            layout = "<stem>_color files (no depth)"
    if not colors and not depths:
        raise SourceError(
            f"no frames in {folder}: expected color/NAME.png with depth/NAME.png, or NAME_color.png with "
            "NAME_depth.png, or colour images alone (PNG or JPEG)"
        )
    if not depths:
        return layout, [(colors[s], None) for s in sorted(colors, key=_natural_key)]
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


def _single_image(path: Path) -> tuple[Path, str, list[tuple[Path, Path | None]]]:
    """(the folder holding camera.yaml, layout, [(colour, depth or None)]) for one image file."""
    stem = path.stem
    if path.parent.name == "color" and (path.parent.parent / CAMERA_FILE).is_file():
        folder = path.parent.parent
        depths = _by_stem(sorted((folder / "depth").iterdir()), DEPTH_SUFFIXES) if (folder / "depth").is_dir() else {}
        return folder, "one image in color/", [(path, depths.get(stem))]
    if not (path.parent / CAMERA_FILE).is_file():
        raise SourceError(
            f"no {CAMERA_FILE} beside {path}: an image needs its camera's intrinsics, e.g. a {CAMERA_FILE} "
            "holding 'color: {width: 4032, height: 3024, fx: 3100, fy: 3100, cx: 2016, cy: 1512}' "
            "(see docs/folder-input.md)"
        )
    depth = None
    if stem.endswith("_color"):
        base = stem[: -len("_color")]
        depth = next((d for d in (path.with_name(base + "_depth" + x) for x in DEPTH_SUFFIXES) if d.is_file()), None)
    return path.parent, "one image file" + ("" if depth else " (no depth)"), [(path, depth)]


# EXIF Orientation -> the steps turning the stored image upright, in order ("t": transpose, "x"/"y": flip).
_ORIENTATION_STEPS = {1: "", 2: "x", 3: "xy", 4: "y", 5: "t", 6: "tx", 7: "txy", 8: "ty"}
_EXIF_ORIENTATION_TAG = 0x0112


def _tiff_orientation(tiff: bytes) -> int:
    """The Orientation tag of an EXIF (TIFF) block's first IFD; 1 when absent or unreadable."""
    if len(tiff) < 8 or tiff[:2] not in (b"II", b"MM"):
        return 1
    order = "<" if tiff[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack_from(order + "I", tiff, 4)
        (count,) = struct.unpack_from(order + "H", tiff, ifd)
        for i in range(count):
            tag, kind, _, value = struct.unpack_from(order + "HHI4s", tiff, ifd + 2 + 12 * i)
            if tag == _EXIF_ORIENTATION_TAG and kind == 3:
                (orientation,) = struct.unpack_from(order + "H", value)
                return orientation if orientation in _ORIENTATION_STEPS else 1
    except struct.error:
        return 1
    return 1


def exif_orientation(path: Path) -> int:
    """EXIF Orientation (1-8) of a JPEG or PNG file; 1 when it has none."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 20)
    except OSError:
        return 1
    if head[:2] == b"\xff\xd8":  # JPEG: markers until the image data
        i = 2
        while i + 4 <= len(head) and head[i] == 0xFF:
            marker, size = head[i + 1], int.from_bytes(head[i + 2 : i + 4], "big")
            if marker == 0xE1 and head[i + 4 : i + 10] == b"Exif\x00\x00":
                return _tiff_orientation(head[i + 10 : i + 2 + size])
            if marker in (0xDA, 0xD9):
                break
            i += 2 + size
        return 1
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        i = 8
        while i + 8 <= len(head):
            size, kind = int.from_bytes(head[i : i + 4], "big"), head[i + 4 : i + 8]
            if kind == b"eXIf":
                return _tiff_orientation(head[i + 8 : i + 8 + size])
            if kind == b"IDAT":
                break
            i += 12 + size
    return 1


def _orient_image(image: np.ndarray, steps: str) -> np.ndarray:
    for step in steps:
        image = image.swapaxes(0, 1) if step == "t" else image[:, ::-1] if step == "x" else image[::-1]
    return np.ascontiguousarray(image)


def _orient_intrinsics(intr: CameraIntrinsics, steps: str) -> CameraIntrinsics:
    """The intrinsics of the image after `steps` (pixel centres at integer coordinates)."""
    w, h, fx, fy, cx, cy = intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
    k1, k2, p1, p2, k3 = intr.coeffs
    for step in steps:
        if step == "t":
            w, h, fx, fy, cx, cy, p1, p2 = h, w, fy, fx, cy, cx, p2, p1
        elif step == "x":
            cx, p2 = w - 1 - cx, -p2
        else:
            cy, p1 = h - 1 - cy, -p1
    return CameraIntrinsics(w, h, fx, fy, cx, cy, (k1, k2, p1, p2, k3))


ASPECT_TOLERANCE = 0.01


def _aspect_matches(w: int, h: int, intr: CameraIntrinsics) -> bool:
    return abs((w / h) / (intr.width / intr.height) - 1.0) <= ASPECT_TOLERANCE


def _scaled(intr: CameraIntrinsics, w: int, h: int) -> CameraIntrinsics:
    """`intr` for the same camera at w x h pixels."""
    if (w, h) == (intr.width, intr.height):
        return intr
    sx, sy = w / intr.width, h / intr.height
    return CameraIntrinsics(
        w, h, intr.fx * sx, intr.fy * sy, (intr.cx + 0.5) * sx - 0.5, (intr.cy + 0.5) * sy - 0.5, intr.coeffs
    )


def _image_intrinsics(path: Path, stored_wh: tuple[int, int], steps: str, intr: CameraIntrinsics, what: str) -> CameraIntrinsics:
    """The intrinsics of the upright image: camera.yaml's for the stored image (turned with it) or for the
    upright image, scaled to its size; SourceError when neither aspect ratio matches."""
    w, h = stored_wh
    if _aspect_matches(w, h, intr):
        return _orient_intrinsics(_scaled(intr, w, h), steps)
    uw, uh = (h, w) if "t" in steps else (w, h)
    if "t" in steps and _aspect_matches(uw, uh, intr):
        return _scaled(intr, uw, uh)
    raise SourceError(
        f"{path} is {uw}x{uh} but {what} is {intr.width}x{intr.height} in {CAMERA_FILE}: aspect ratios "
        f"{uw / uh:.4f} and {intr.width / intr.height:.4f} differ by more than {ASPECT_TOLERANCE:.0%}, so its "
        f"intrinsics cannot be scaled (give them under per_image: {path.stem})"
    )


def _imread(path: Path, flags: int, what: str) -> np.ndarray:
    """cv2.imread, with OpenCV's own failures (a header over its pixel limit, a damaged file) as one
    SourceError; None from OpenCV (not an image it reads) is one too."""
    try:
        image = cv2.imread(str(path), flags)
    except cv2.error as exc:
        too_big = "CV_IO_MAX_IMAGE_PIXELS" in str(exc) or "MAX_IMAGE" in str(exc)
        why = ("its header gives more pixels than OpenCV reads (a damaged or hostile file?)" if too_big
               else "OpenCV failed to decode it")
        raise SourceError(f"cannot read {what} {path}: {why}") from None
    if image is None:
        raise SourceError(f"cannot read {what} {path}")
    return image


def _read_color(path: Path) -> tuple[np.ndarray, str]:
    """(the image as stored, RGB; the steps turning it upright from its EXIF Orientation). A grey image is
    read as three equal channels."""
    bgr = _imread(path, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION, "colour image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), _ORIENTATION_STEPS[exif_orientation(path)]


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
    depth = _imread(path, cv2.IMREAD_UNCHANGED, "depth image")
    if depth.dtype != np.uint16 or depth.ndim != 2:
        channels = 1 if depth.ndim == 2 else depth.shape[2]
        raise SourceError(f"depth image {path} must be a 1-channel 16-bit PNG, got {depth.dtype} x{channels}")
    return depth


def _check_size(path: Path, image: np.ndarray, intr: CameraIntrinsics, what: str) -> None:
    h, w = image.shape[:2]
    if (w, h) != (intr.width, intr.height):
        raise SourceError(f"{path} is {w}x{h} but {what} is {intr.width}x{intr.height}")


def _read_timestamps(path: Path, count: int) -> list[float]:
    """One time in seconds per non-blank line, finite and increasing: the tracker and the camera-motion
    estimate divide by the time between frames, so a repeated or backward time is refused here (naming its
    line) rather than passed on. A line that is not a number is named by its number only: the file may be
    any file (`timestamps: /etc/passwd`), so its text is not echoed."""
    if not path.exists():
        raise SourceError(f"timestamps file not found: {path}")
    text = yaml_load.read_text(path, SourceError, "timestamps file")
    values: list[float] = []
    lines: list[int] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            value = float(line)
        except ValueError:
            raise SourceError(f"{path} line {n}: not a time in seconds (one number per line)") from None
        if not np.isfinite(value):
            raise SourceError(f"{path} line {n}: a time must be a finite number of seconds, got {value}")
        if values and value <= values[-1]:
            raise SourceError(
                f"{path} line {n}: {value:g} s is not after line {lines[-1]}'s {values[-1]:g} s "
                "(times must increase from frame to frame)"
            )
        values.append(value)
        lines.append(n)
    if len(values) != count:
        raise SourceError(f"{path} holds {len(values)} timestamps for {count} frames")
    return values


# Depth cameras see from a few centimetres (D405) to about 20 m (D455 outdoors); a depth scale that puts
# the scene's median depth outside this is a unit mix-up (millimetre files read as metres, or the reverse).
SCENE_DEPTH_RANGE_M = (0.05, 20.0)
_COMMON_DEPTH_SCALES = {
    0.001: "millimetres", 0.0001: "0.1 mm units", 0.0002: "1/5000 m (TUM, Kinect v1 PNGs)", 1.0: "metres",
}
_SCALE_PROBE_FRAMES = 5


def check_depth_scale(median_units: float, depth_scale: float, where: str) -> None:
    """SourceError when the median depth (raw units) times `depth_scale` (m per unit) is no scene a depth
    camera sees, naming a scale that would fit."""
    low, high = SCENE_DEPTH_RANGE_M
    median_m = median_units * depth_scale
    if low <= median_m <= high:
        return
    fitting = [s for s in _COMMON_DEPTH_SCALES if low <= median_units * s <= high]
    # the likeliest: the one putting the scene nearest the 1 m a survey is usually taken at
    best = min(fitting, key=lambda s: abs(np.log(median_units * s)), default=None)
    hint = "" if best is None else (
        f" (at depth_scale: {best:g}, {_COMMON_DEPTH_SCALES[best]}, it is {median_units * best:.3g} m)"
    )
    raise SourceError(
        f"{where}: depth_scale {depth_scale:g} m per unit puts the scene's median depth at {median_m:.3g} m, outside "
        f"the {low:g}-{high:g} m a depth camera sees: the depth unit is probably mixed up{hint}"
    )


class FolderSource(Source):
    """Frames from a folder of colour images (with depth, or without) described by camera.yaml, or from one
    image file with camera.yaml beside it (see the module doc)."""

    kind = "folder"
    accepts_description = f"a folder of frames with {CAMERA_FILE} or a PNG/JPEG image"
    replayable = True

    @classmethod
    def accepts(cls, spec: str) -> bool:
        path = Path(spec).expanduser()
        return (path / CAMERA_FILE).is_file() or (path.is_file() and path.suffix.lower() in COLOR_SUFFIXES)

    @classmethod
    def from_spec(cls, spec: str, config: SourceOptions) -> FolderSource:
        return cls(Path(spec).expanduser())

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        if self.path.is_file() and self.path.suffix.lower() in COLOR_SUFFIXES:
            folder, self.layout, self.pairs = _single_image(self.path)
            cam = _load_camera(folder)
        elif self.path.is_dir():
            folder = self.path
            cam = _load_camera(folder)
            self.layout, self.pairs = _find_pairs(folder)
        else:
            raise SourceError(f"frame folder not found: {self.path}")
        self.has_depth = all(depth is not None for _, depth in self.pairs)
        self.color_intrinsics = cam.color.to_intrinsics()
        self.per_image = {stem: c.to_intrinsics() for stem, c in cam.per_image.items()}
        unknown = sorted(set(self.per_image) - {color.stem for color, _ in self.pairs})
        if unknown:
            raise SourceError(f"{folder / CAMERA_FILE}: per_image names images that are not there: {', '.join(unknown[:3])}")
        self.depth_to_color = _extrinsics(cam, folder / CAMERA_FILE)
        self.depth_intrinsics = cam.depth.to_intrinsics() if cam.depth is not None else self.color_intrinsics
        self.depth_scale = cam.depth_scale
        self.mirror = cam.mirror
        self.registered = (
            not self.has_depth
            or cam.depth_registered
            or cam.depth is None
            or (
                self.depth_intrinsics == self.color_intrinsics
                and np.allclose(self.depth_to_color.rotation, np.eye(3))
                and not self.depth_to_color.translation.any()
            )
        )
        if self.has_depth:
            self._check_depth_scale(folder / CAMERA_FILE)
        if cam.timestamps is not None:
            self.timestamps = _read_timestamps(folder / cam.timestamps, len(self.pairs))
            timing = cam.timestamps
        else:
            fps = cam.fps or DEFAULT_FPS
            self.timestamps = [i / fps for i in range(len(self.pairs))]
            timing = f"{fps:g} fps" + ("" if cam.fps else " (default)")
        self.info.update(
            path=str(self.path),
            layout=self.layout,
            frames=len(self.pairs),
            depth=self.has_depth,
            color_intrinsics=self.color_intrinsics.to_dict(),
            depth_intrinsics=self.depth_intrinsics.to_dict(),
            depth_to_color=self.depth_to_color.to_dict(),
            depth_scale=self.depth_scale,
            depth_registered=self.registered,
            mirror=self.mirror,
            timestamps=timing,
        )
        if self.per_image:
            self.info["per_image_intrinsics"] = sorted(self.per_image)

    def _check_depth_scale(self, where: Path) -> None:
        """The depth scale against the first frames with depth (the module's SCENE_DEPTH_RANGE_M)."""
        for _, depth_path in self.pairs[:_SCALE_PROBE_FRAMES]:
            assert depth_path is not None
            depth = _read_depth(depth_path)
            valid = depth[depth > 0]
            if valid.size:
                check_depth_scale(float(np.median(valid)), self.depth_scale, f"{where} with {depth_path.name}")
                return

    def _color_intrinsics(self, path: Path, stored: np.ndarray, steps: str) -> CameraIntrinsics:
        h, w = stored.shape[:2]
        own = self.per_image.get(path.stem)
        if own is None:
            return _image_intrinsics(path, (w, h), steps, self.color_intrinsics, "the colour camera")
        uw, uh = (h, w) if "t" in steps else (w, h)
        if (uw, uh) != (own.width, own.height):
            raise SourceError(f"{path} is {uw}x{uh} upright but per_image gives it {own.width}x{own.height} in {CAMERA_FILE}")
        return own

    def read(self, index: int) -> Frame:
        """Frame `index` (0-based, sorted stem order)."""
        color_path, depth_path = self.pairs[index]
        t0 = time.perf_counter()
        stored, steps = _read_color(color_path)
        color_intr = self._color_intrinsics(color_path, stored, steps)
        color = _orient_image(stored, steps)
        depth_intr = color_intr
        if depth_path is None:
            depth = np.zeros(color.shape[:2], dtype=np.uint16)
        else:
            depth = _read_depth(depth_path)
            if self.registered:
                _check_size(depth_path, depth, color_intr, f"its colour image {color_path.name} (depth is registered)")
            else:
                dh, dw = depth.shape
                depth_intr = _image_intrinsics(depth_path, (dw, dh), "", self.depth_intrinsics, "the depth camera")
        if self.mirror:
            color = np.ascontiguousarray(color[:, ::-1])
            depth = np.ascontiguousarray(depth[:, ::-1])
        t1 = time.perf_counter()
        if not self.registered:
            depth = geometry.register_depth(depth, depth_intr, color_intr, self.depth_to_color, self.depth_scale)
        t2 = time.perf_counter()
        self._add_time("decode", (t1 - t0) * 1000.0)
        self._add_time("align", (t2 - t1) * 1000.0)
        return Frame(
            index=index,
            timestamp_s=self.timestamps[index],
            color=color,
            depth=depth,
            depth_scale=self.depth_scale,
            intrinsics=color_intr,
            depth_intrinsics=depth_intr,
            depth_to_color=self.depth_to_color,
            name=color_path.stem,
        )

    def raw_depth(self, index: int) -> np.ndarray | None:
        """Frame `index`'s depth in the depth camera (un-mirrored like read()'s, not registered), for
        fieldsize.registration_check to re-register with variants of depth_to_color; None when the files
        hold registered depth or none."""
        depth_path = self.pairs[index][1]
        if self.registered or depth_path is None:
            return None
        depth = _read_depth(depth_path)
        return np.ascontiguousarray(depth[:, ::-1]) if self.mirror else depth

    def frames(self) -> Iterator[Frame]:
        for index in range(len(self.pairs)):
            yield self.read(index)
