"""Records that flow between stages: small frozen dataclasses of numpy arrays, validated on creation.

Units: pixels for image coordinates, metres for extrinsic translations (the RealSense convention),
millimetres for every measurement a user sees. Camera frame: x right, y down, z forward.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, ClassVar

from fieldsize.lazy import lazy_module

if TYPE_CHECKING:
    import numpy as np

    from fieldsize.fruit_table import FruitTable
else:  # a missing input is told without loading numpy (see fieldsize.sources)
    np = lazy_module("numpy", globals(), "np")


class Flag(enum.IntFlag):
    """Why a measurement may not be trusted. Stored per detection as a bit field; never drops a row."""

    NONE = 0
    NO_DEPTH = enum.auto()  # no valid depth in the sampling region
    LOW_DEPTH_FILL = enum.auto()  # less than the sampler's minimum valid fraction
    EDGE_CUT = enum.auto()  # the box touches the image border: the fruit may be cut
    SHAPE_REJECTED = enum.auto()  # the detector's shape test failed (e.g. ellipse criteria)
    OUT_OF_RANGE = enum.auto()  # depth outside the sampler's accepted range
    SIZE_FALLBACK = enum.auto()  # the sizer could not use its method and fell back to the box
    OCCLUDED = enum.auto()  # the fruit looks partly hidden
    PARTIAL = enum.auto()  # too little of the outline seen to complete it: the size is of the visible part only
    # the depth check (fieldsize.depth_check): not a fruit, and why; or not enough depth to tell
    NOT_FRUIT = enum.auto()  # failed the depth check: never sizes a fruit
    FLAT = enum.auto()  # no depth step back along its outline: a patch of a surface, not a body in front of it
    OUT_OF_WORKING_DISTANCE = enum.auto()  # its front lies outside the profile's working distance
    IMPLAUSIBLE_SIZE = enum.auto()  # its metric size lies outside the profile's range for the fruit
    DEPTH_UNCHECKED = enum.auto()  # too little depth inside or around it to check it
    NOT_CONVEX = enum.auto()  # steps back at its outline but its surface does not bulge like a fruit's: a flat board
    # RGB-only ranging by a reference object of known size (the `reference` sampler)
    REFERENCE = enum.auto()  # a reference object (e.g. a tennis ball), not a fruit: never counted, sized or exported
    RANGED_BY_REFERENCE = enum.auto()  # its distance is that of a reference of known size (nearest, or their plane)
    NO_REFERENCE = enum.auto()  # no usable reference in the frame to range it by: not sized
    # the detector alone was not sure (a weak colour): kept only because the depth check found a fruit there
    WEAK_EVIDENCE = enum.auto()

    @classmethod
    def describe(cls, value: int) -> str:
        """'no_depth|edge_cut' for a bit field, '' when no flag is set."""
        return _flag_names(int(value))


@functools.lru_cache(maxsize=4096)  # a survey meets a handful of combinations, described once per detection
def _flag_names(value: int) -> str:
    return "|".join(f.name.lower() for f in Flag if f.value and value & f.value)  # type: ignore[union-attr]


def _check(name: str, array: np.ndarray, shape: tuple[int | None, ...], n: int | None = None) -> None:
    if array.ndim != len(shape):
        raise ValueError(f"{name}: expected {len(shape)} dimensions {shape}, got shape {array.shape}")
    for axis, (want, got) in enumerate(zip(shape, array.shape)):
        if want is not None and want != got:
            raise ValueError(f"{name}: expected shape {shape}, got {array.shape} (axis {axis})")
    if n is not None and array.shape[0] != n:
        raise ValueError(f"{name}: expected {n} rows to match the other fields, got {array.shape[0]}")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera with optional Brown-Conrady distortion (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"intrinsics: image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"intrinsics: focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if len(self.coeffs) != 5:
            raise ValueError(f"intrinsics: expected 5 distortion coefficients, got {len(self.coeffs)}")
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(c != 0.0 for c in self.coeffs)

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "coeffs": list(self.coeffs),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraIntrinsics:
        return cls(
            width=int(d["width"]),
            height=int(d["height"]),
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            coeffs=tuple(d.get("coeffs", (0.0,) * 5)),
        )


@dataclass(frozen=True)
class Extrinsics:
    """Rigid transform p_to = R @ p_from + t, translation in metres."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3) if np.size(self.rotation) == 9 else None
        if r is None:
            raise ValueError(f"extrinsics: rotation must have 9 values, got shape {np.shape(self.rotation)}")
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,):
            raise ValueError(f"extrinsics: translation must have 3 values, got shape {t.shape}")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-4):
            raise ValueError("extrinsics: rotation is not orthonormal")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> Extrinsics:
        return cls()

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (N, 3) points in metres."""
        return np.asarray(points) @ self.rotation.T + self.translation

    def inverse(self) -> Extrinsics:
        rt = self.rotation.T
        return Extrinsics(rt, -rt @ self.translation)

    def to_dict(self) -> dict[str, Any]:
        return {"rotation": self.rotation.reshape(-1).tolist(), "translation": self.translation.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Extrinsics:
        return cls(np.asarray(d["rotation"], dtype=np.float64), np.asarray(d["translation"], dtype=np.float64))


@dataclass(frozen=True, eq=False)
class Frame:
    """One colour image with depth registered to it (same size, same camera model).

    `depth` holds raw sensor units; `depth_scale` is metres per unit (0.001 for millimetre depth).
    Zero means no depth.
    """

    index: int
    timestamp_s: float
    color: np.ndarray  # (H, W, 3) uint8, RGB
    depth: np.ndarray  # (H, W) uint16, aligned to color
    depth_scale: float
    intrinsics: CameraIntrinsics  # of the colour camera, which depth is aligned to
    depth_intrinsics: CameraIntrinsics | None = None  # of the depth camera before alignment
    depth_to_color: Extrinsics | None = None
    name: str | None = None  # the image file's stem where frames come from files (labels match it); else None

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.color.dtype != np.uint8:
            raise ValueError(f"frame.color: expected uint8, got {self.color.dtype}")
        _check("frame.color", self.color, (h, w, 3))
        if self.depth.dtype != np.uint16:
            raise ValueError(f"frame.depth: expected uint16, got {self.depth.dtype}")
        _check("frame.depth", self.depth, (h, w))
        if not self.depth_scale > 0:
            raise ValueError(f"frame.depth_scale: must be positive, got {self.depth_scale}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.intrinsics.height, self.intrinsics.width

    @property
    def depth_mm_per_unit(self) -> float:
        return self.depth_scale * 1000.0

    def depth_mm(self, region: tuple[slice, slice] | None = None) -> np.ndarray:
        """Depth in millimetres as float32 (0 where invalid), for the whole frame or a region."""
        d = self.depth if region is None else self.depth[region]
        return d.astype(np.float32) * np.float32(self.depth_mm_per_unit)


class _Record:
    """Struct-of-arrays behaviour shared by the per-detection records: len, boolean/int indexing, empty()."""

    _row_fields: ClassVar[tuple[str, ...]] = ()

    def __len__(self) -> int:
        return int(getattr(self, self._row_fields[0]).shape[0])

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        index = np.asarray(index)
        if index.dtype == bool and index.shape != (len(self),):
            raise IndexError(f"boolean index has shape {index.shape}, record has {len(self)} rows")
        changes = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray) and f.name in self._row_fields:
                changes[f.name] = value[index]
        return replace(self, **changes)  # type: ignore[type-var]

    def with_flags(self, mask: np.ndarray, flag: Flag) -> Any:
        """A copy with `flag` set where `mask` is true."""
        flags = self.flags.copy()
        flags[np.asarray(mask, dtype=bool)] |= int(flag)
        return replace(self, flags=flags)  # type: ignore[type-var]


@dataclass(frozen=True, eq=False)
class Detections(_Record):
    """Boxes in colour pixels (x1, y1, x2, y2), one row per detection; optional full-frame masks."""

    xyxy: np.ndarray
    confidence: np.ndarray
    class_id: np.ndarray
    class_name: np.ndarray  # object array of str
    mask: np.ndarray | None = None  # (N, H, W) bool, when the detector segments
    flags: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    track_id: np.ndarray | None = None  # (N,) int, set by the survey's tracker; -1 for none

    _row_fields: ClassVar[tuple[str, ...]] = (
        "xyxy", "confidence", "class_id", "class_name", "mask", "flags", "track_id"
    )

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy, dtype=np.float64).reshape(-1, 4) if np.size(self.xyxy) else np.zeros((0, 4))
        n = xyxy.shape[0]
        object.__setattr__(self, "xyxy", xyxy)
        object.__setattr__(self, "confidence", np.asarray(self.confidence, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "class_id", np.asarray(self.class_id, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "class_name", np.asarray(self.class_name, dtype=object).reshape(-1))
        flags = np.asarray(self.flags, dtype=np.int64).reshape(-1)
        if flags.size == 0 and n:
            flags = np.zeros(n, np.int64)
        object.__setattr__(self, "flags", flags)
        for name in ("confidence", "class_id", "class_name", "flags"):
            _check(f"detections.{name}", getattr(self, name), (None,), n)
        if self.mask is not None:
            mask = np.asarray(self.mask, dtype=bool)
            if mask.ndim != 3 or mask.shape[0] != n:
                raise ValueError(f"detections.mask: expected shape ({n}, H, W), got {mask.shape}")
            object.__setattr__(self, "mask", mask)
        if self.track_id is not None:
            track_id = np.asarray(self.track_id, dtype=np.int64).reshape(-1)
            _check("detections.track_id", track_id, (None,), n)
            object.__setattr__(self, "track_id", track_id)
        if n and np.any(xyxy[:, 2] < xyxy[:, 0]) or n and np.any(xyxy[:, 3] < xyxy[:, 1]):
            raise ValueError("detections.xyxy: boxes must have x2 >= x1 and y2 >= y1")

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, dtype=object))

    @property
    def center(self) -> np.ndarray:
        """(N, 2) box centres in pixels."""
        return np.stack([(self.xyxy[:, 0] + self.xyxy[:, 2]) / 2, (self.xyxy[:, 1] + self.xyxy[:, 3]) / 2], axis=1)

    @property
    def wh(self) -> np.ndarray:
        """(N, 2) box widths and heights in pixels."""
        return np.stack([self.xyxy[:, 2] - self.xyxy[:, 0], self.xyxy[:, 3] - self.xyxy[:, 1]], axis=1)

    def box_slices(self, i: int, shape: tuple[int, int]) -> tuple[slice, slice]:
        """Row and column slices of box i, clipped to an image of `shape` (at least one pixel)."""
        h, w = shape
        x1, y1, x2, y2 = (float(v) for v in self.xyxy[i])
        c0 = min(max(math.floor(x1), 0), w - 1)
        r0 = min(max(math.floor(y1), 0), h - 1)
        c1 = min(max(math.ceil(x2), c0 + 1), w)
        r1 = min(max(math.ceil(y2), r0 + 1), h)
        return slice(r0, r1), slice(c0, c1)


@dataclass(frozen=True, eq=False)
class DepthSamples(_Record):
    """The depth a sampler chose for each detection, aligned row for row with the detections.

    `depth_mm` is the distance along z to the sampled surface (NaN when none). `pixel` is the colour
    pixel the depth stands for (u, v); sizers deproject it for X and Y. `region` optionally holds the
    pixels the sampler kept (full-frame bool masks) so sizers and the recording can reuse them.
    A sampler that fits a shape model may also give the fruit's centre (`center_mm`, (N, 3), colour
    camera frame) and radius (`radius_mm`); NaN rows where it could not. `silhouette_xyxy` is the
    whole fruit's box (pixel-edge coordinates) when the sampler completed an outline partly hidden
    by something nearer, so that a sizer need not do that again. `outline_visible` is the share of the
    mask's outline where the fruit really ends (1: nothing hides it), for weighing views of one fruit.
    `depth_sigma_mm` is the 1-sigma uncertainty of `depth_mm` where the sampler models it (a reference-ranged
    photo); fusion then uses it instead of the stereo depth-noise model.
    """

    depth_mm: np.ndarray
    valid_fraction: np.ndarray
    pixel: np.ndarray
    flags: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    region: np.ndarray | None = None
    center_mm: np.ndarray | None = None
    radius_mm: np.ndarray | None = None
    silhouette_xyxy: np.ndarray | None = None
    outline_visible: np.ndarray | None = None
    depth_sigma_mm: np.ndarray | None = None  # (N,) 1-sigma of depth_mm where the sampler knows it (NaN: not)

    _row_fields: ClassVar[tuple[str, ...]] = (
        "depth_mm", "valid_fraction", "pixel", "flags", "region", "center_mm", "radius_mm", "silhouette_xyxy",
        "outline_visible", "depth_sigma_mm",
    )

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth_mm, dtype=np.float64).reshape(-1)
        n = depth.shape[0]
        object.__setattr__(self, "depth_mm", depth)
        object.__setattr__(self, "valid_fraction", np.asarray(self.valid_fraction, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "pixel", np.asarray(self.pixel, dtype=np.float64).reshape(n, 2))
        flags = np.asarray(self.flags, dtype=np.int64).reshape(-1)
        object.__setattr__(self, "flags", flags if flags.size or not n else np.zeros(n, np.int64))
        for name in ("valid_fraction", "flags"):
            _check(f"depth_samples.{name}", getattr(self, name), (None,), n)
        if self.region is not None:
            region = np.asarray(self.region, dtype=bool)
            if region.ndim != 3 or region.shape[0] != n:
                raise ValueError(f"depth_samples.region: expected shape ({n}, H, W), got {region.shape}")
            object.__setattr__(self, "region", region)
        if self.center_mm is not None:
            center = np.asarray(self.center_mm, dtype=np.float64)
            _check("depth_samples.center_mm", center, (n, 3))
            object.__setattr__(self, "center_mm", center)
        if self.radius_mm is not None:
            radius = np.asarray(self.radius_mm, dtype=np.float64).reshape(-1)
            _check("depth_samples.radius_mm", radius, (None,), n)
            object.__setattr__(self, "radius_mm", radius)
        if self.silhouette_xyxy is not None:
            boxes = np.asarray(self.silhouette_xyxy, dtype=np.float64)
            _check("depth_samples.silhouette_xyxy", boxes, (n, 4))
            object.__setattr__(self, "silhouette_xyxy", boxes)
        if self.outline_visible is not None:
            visible = np.asarray(self.outline_visible, dtype=np.float64).reshape(-1)
            _check("depth_samples.outline_visible", visible, (None,), n)
            object.__setattr__(self, "outline_visible", visible)
        if self.depth_sigma_mm is not None:
            sigma = np.asarray(self.depth_sigma_mm, dtype=np.float64).reshape(-1)
            _check("depth_samples.depth_sigma_mm", sigma, (None,), n)
            object.__setattr__(self, "depth_sigma_mm", sigma)

    @classmethod
    def empty(cls) -> DepthSamples:
        return cls(np.zeros(0), np.zeros(0), np.zeros((0, 2)))


@dataclass(frozen=True, eq=False)
class Measurements(_Record):
    """Each detection's fruit centre (mm, colour camera frame) and size (mm), row for row."""

    center_mm: np.ndarray  # (N, 3) x, y, z of the fruit centre
    height_mm: np.ndarray
    width_mm: np.ndarray
    flags: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mass_g: np.ndarray | None = None  # set by the profile's mass model after sizing
    world_mm: np.ndarray | None = None  # (N, 3) centre in the world frame, set by the world stage (a mount)

    _row_fields: ClassVar[tuple[str, ...]] = ("center_mm", "height_mm", "width_mm", "flags", "mass_g", "world_mm")

    def __post_init__(self) -> None:
        center = np.asarray(self.center_mm, dtype=np.float64).reshape(-1, 3)
        n = center.shape[0]
        object.__setattr__(self, "center_mm", center)
        object.__setattr__(self, "height_mm", np.asarray(self.height_mm, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "width_mm", np.asarray(self.width_mm, dtype=np.float64).reshape(-1))
        flags = np.asarray(self.flags, dtype=np.int64).reshape(-1)
        object.__setattr__(self, "flags", flags if flags.size or not n else np.zeros(n, np.int64))
        for name in ("height_mm", "width_mm", "flags"):
            _check(f"measurements.{name}", getattr(self, name), (None,), n)
        if self.mass_g is not None:
            mass = np.asarray(self.mass_g, dtype=np.float64).reshape(-1)
            _check("measurements.mass_g", mass, (None,), n)
            object.__setattr__(self, "mass_g", mass)
        if self.world_mm is not None:
            world = np.asarray(self.world_mm, dtype=np.float64)
            _check("measurements.world_mm", world, (None, 3), n)
            object.__setattr__(self, "world_mm", world)

    @classmethod
    def empty(cls) -> Measurements:
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(0))


@dataclass(frozen=True, eq=False)
class FrameResult:
    """A frame and everything measured on it; what sinks receive.

    `fruits` is set on the frames after which the fruit stage rewrote its fruit table (every
    `fusion.rewrite_every` frames or so, when the survey tracks fruit).
    """

    frame: Frame
    detections: Detections
    samples: DepthSamples
    measurements: Measurements
    timings_ms: dict[str, float] = field(default_factory=dict)
    fruits: FruitTable | None = None

    def __post_init__(self) -> None:
        n = len(self.detections)
        if len(self.samples) != n or len(self.measurements) != n:
            raise ValueError(
                f"frame result: {n} detections but {len(self.samples)} samples and "
                f"{len(self.measurements)} measurements"
            )

    @property
    def flags(self) -> np.ndarray:
        return self.detections.flags | self.samples.flags | self.measurements.flags

    def __len__(self) -> int:
        return len(self.detections)
