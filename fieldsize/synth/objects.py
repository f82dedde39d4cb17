"""Scene objects and their ray intersections: spheroid fruit, leaf discs, stem cylinders and backdrop planes.

Objects live in the world (mm); `in_camera(R, t)` gives the same object in a camera frame, where every ray
starts at the origin and runs along (x, y, 1), so the ray parameter of a hit is its z. `intersect(X, Y)`
takes broadcastable arrays of normalised image coordinates and returns z (NaN where the ray misses).
`image_box` bounds the object's projection in pixels (unclipped), or is None where the object is not wholly
in front of the camera; rendering only casts rays inside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from fieldsize.synth.texture import PlaneTexture
from fieldsize.types import CameraIntrinsics

_NEAR_MM = 1.0
_OUTLINE_COS = np.cos(np.linspace(0, 2 * np.pi, 24, endpoint=False))[:, None]
_OUTLINE_SIN = np.sin(np.linspace(0, 2 * np.pi, 24, endpoint=False))[:, None]
Box = tuple[float, float, float, float]


def _project_box(intr: CameraIntrinsics, points: np.ndarray, margin_px: float = 1.0) -> Box | None:
    if np.any(points[:, 2] <= _NEAR_MM):
        return None
    u = intr.fx * points[:, 0] / points[:, 2] + intr.cx
    v = intr.fy * points[:, 1] / points[:, 2] + intr.cy
    return (u.min() - margin_px, v.min() - margin_px, u.max() + margin_px, v.max() + margin_px)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True, eq=False)
class Fruit:
    """A spheroid: diameter `height_mm` along its vertical `axis`, `width_mm` across it.

    `waves` (k, 4): texture waves (direction xyz scaled by frequency, phase) over the surface direction in
    the world frame, so the skin pattern stays on the fruit as the camera moves.
    """

    fruit_id: int
    center: np.ndarray
    height_mm: float
    width_mm: float
    ripeness: str
    albedo: tuple[float, float, float]
    blush: tuple[float, float, float]
    blush_direction: np.ndarray  # world unit vector the blush is centred on
    blush_amount: float  # 0 none .. 1 nearly all
    waves: np.ndarray
    class_name: str = "tomato"
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))  # world vertical (y is down)
    world_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))  # camera-to-world, once in a camera frame
    kind = "fruit"

    @property
    def radii(self) -> tuple[float, float]:
        return self.width_mm / 2.0, self.height_mm / 2.0

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return self.center, max(self.radii)

    @cached_property
    def shape_matrix(self) -> np.ndarray:
        """M with (p - c)^T M (p - c) = 1 on the surface."""
        rh, rv = self.radii
        a = self.axis
        return np.eye(3) / rh**2 + (1.0 / rv**2 - 1.0 / rh**2) * np.outer(a, a)

    def in_camera(self, r: np.ndarray, t: np.ndarray) -> Fruit:
        return replace(self, center=r @ self.center + t, axis=r @ self.axis, world_rotation=r.T)

    def intersect(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        m = self.shape_matrix
        mc = m @ self.center
        a = m[0, 0] * x * x + m[1, 1] * y * y + m[2, 2] + 2 * (m[0, 1] * x * y + m[0, 2] * x + m[1, 2] * y)
        b = mc[0] * x + mc[1] * y + mc[2]
        c = float(self.center @ mc) - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            z = (b - np.sqrt(disc)) / a
        return np.where((disc >= 0) & (z > 0), z, np.nan)

    def normal(self, p: np.ndarray) -> np.ndarray:
        return _unit((p - self.center) @ self.shape_matrix)

    def image_box(self, intr: CameraIntrinsics) -> Box | None:
        """The exact silhouette box, from the image of the dual quadric (Hartley & Zisserman, 8.3)."""
        if self.center[2] - max(self.radii) <= _NEAR_MM:
            return None
        m = self.shape_matrix
        mc = m @ self.center
        q = np.zeros((4, 4))
        q[:3, :3] = m
        q[:3, 3] = q[3, :3] = -mc
        q[3, 3] = self.center @ mc - 1.0
        dual = intr.matrix @ np.linalg.inv(q)[:3, :3] @ intr.matrix.T

        def tangents(i: int) -> tuple[float, float]:
            # lines u = s (i=0) or v = s (i=1): dual[i,i] - 2 s dual[i,2] + s^2 dual[2,2] = 0
            a, b, c = dual[2, 2], dual[i, 2], dual[i, i]
            root = np.sqrt(max(b * b - a * c, 0.0))
            s1, s2 = (b - root) / a, (b + root) / a
            return min(s1, s2), max(s1, s2)

        u1, u2 = tangents(0)
        v1, v2 = tangents(1)
        return (u1, v1, u2, v2)

    def surface_direction_world(self, p: np.ndarray) -> np.ndarray:
        """Unit vectors from the centre to camera-frame points, expressed in the world frame."""
        return _unit((p - self.center) @ self.world_rotation.T)


@dataclass(frozen=True, eq=False)
class Leaf:
    """A flat leaf: a pointed, slightly lobed ellipse of half-length `half_length` along `axis1`."""

    center: np.ndarray
    normal_vector: np.ndarray
    axis1: np.ndarray  # unit, in the leaf plane, base -> tip
    half_length: float
    half_width: float
    albedo: tuple[float, float, float]
    lobes: float  # lobe count along the blade
    lobe_phase: float
    kind = "leaf"

    @cached_property
    def axis2(self) -> np.ndarray:
        return np.cross(self.normal_vector, self.axis1)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return self.center, self.half_length  # the blade is never wider than 1.1 x 0.6 of its length

    def in_camera(self, r: np.ndarray, t: np.ndarray) -> Leaf:
        return replace(self, center=r @ self.center + t, normal_vector=r @ self.normal_vector, axis1=r @ self.axis1)

    def local(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z, s1, s2) of each ray's hit on the leaf's plane; s1, s2 in half-lengths/half-widths."""
        n, c = self.normal_vector, self.center
        with np.errstate(divide="ignore", invalid="ignore"):
            z = float(n @ c) / (n[0] * x + n[1] * y + n[2])
        e1, e2 = self.axis1, self.axis2
        s1 = (z * (e1[0] * x + e1[1] * y + e1[2]) - float(e1 @ c)) / self.half_length
        s2 = (z * (e2[0] * x + e2[1] * y + e2[2]) - float(e2 @ c)) / self.half_width
        return z, s1, s2

    @staticmethod
    def profile(s1: np.ndarray, lobes: float, phase: float) -> np.ndarray:
        """Half-width (in half-widths) of the blade at s1 in -1..1: pointed tip, fuller base, shallow lobes."""
        core = np.clip(1.0 - s1 * s1, 0.0, None) ** 0.7 * (1.0 - 0.3 * s1)
        return core * (1.0 + 0.07 * np.sin(lobes * np.pi * s1 + phase))

    def intersect(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        z, s1, s2 = self.local(x, y)
        with np.errstate(invalid="ignore"):
            inside = (z > 0) & (np.abs(s1) < 1.0) & (np.abs(s2) <= self.profile(s1, self.lobes, self.lobe_phase))
        return np.where(inside, z, np.nan)

    def normal(self, p: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.normal_vector, p.shape)

    def image_box(self, intr: CameraIntrinsics) -> Box | None:
        along, across = self.half_length * self.axis1, 1.12 * self.half_width * self.axis2
        pts = self.center + _OUTLINE_COS * along + _OUTLINE_SIN * across
        return _project_box(intr, pts, margin_px=2.0)


@dataclass(frozen=True, eq=False)
class Stem:
    """A cylinder of `radius` from `start` to `end` (open ends; stems are long and thin)."""

    start: np.ndarray
    end: np.ndarray
    radius: float
    albedo: tuple[float, float, float]
    kind = "stem"

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return (self.start + self.end) / 2, float(np.linalg.norm(self.end - self.start)) / 2 + self.radius

    def in_camera(self, r: np.ndarray, t: np.ndarray) -> Stem:
        return replace(self, start=r @ self.start + t, end=r @ self.end + t)

    def intersect(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        axis = self.end - self.start
        length = float(np.linalg.norm(axis))
        w = axis / length
        s = self.start
        m = -(s - (s @ w) * w)  # the origin's offset from the axis, perpendicular to it
        dw = w[0] * x + w[1] * y + w[2]
        a = x * x + y * y + 1.0 - dw * dw
        b = m[0] * x + m[1] * y + m[2]
        c = float(m @ m) - self.radius**2
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            z = (-b - np.sqrt(disc)) / a
        along = z * dw - float(s @ w)
        return np.where((disc >= 0) & (z > 0) & (along >= 0) & (along <= length), z, np.nan)

    def normal(self, p: np.ndarray) -> np.ndarray:
        w = _unit(self.end - self.start)
        q = p - self.start
        return _unit(q - (q @ w)[..., None] * w)

    def image_box(self, intr: CameraIntrinsics) -> Box | None:
        r = self.radius
        corners = np.array([[dx, dy, dz] for dx in (-r, r) for dy in (-r, r) for dz in (-r, r)])
        pts = np.concatenate([self.start + corners, self.end + corners])
        return _project_box(intr, pts)


@dataclass(frozen=True, eq=False)
class Backdrop:
    """A textured plane: the wall behind a lab scene, far foliage, the ground, or a calibration target.

    `axis1` is the in-plane direction of the texture's u axis; the texture's v runs along normal x axis1.
    Unbounded unless `half_extent_mm` (along axis1, axis2) makes it a rectangle centred on `point` (a plate).
    """

    point: np.ndarray
    normal_vector: np.ndarray  # unit, pointing away from the cameras
    axis1: np.ndarray
    texture: PlaneTexture
    half_extent_mm: tuple[float, float] | None = None
    depth_visible: bool = True  # False: the depth camera finds nothing there (sky: no texture, out of range)
    kind = "backdrop"

    @cached_property
    def axis2(self) -> np.ndarray:
        return np.cross(self.normal_vector, self.axis1)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        if self.half_extent_mm is None:
            return self.point, np.inf
        return self.point, float(np.hypot(*self.half_extent_mm))

    def in_camera(self, r: np.ndarray, t: np.ndarray) -> Backdrop:
        return replace(self, point=r @ self.point + t, normal_vector=r @ self.normal_vector, axis1=r @ self.axis1)

    def intersect(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        n = self.normal_vector
        with np.errstate(divide="ignore", invalid="ignore"):
            z = float(n @ self.point) / (n[0] * x + n[1] * y + n[2])
            hit = z > 0
            if self.half_extent_mm is not None:
                for axis, half in zip((self.axis1, self.axis2), self.half_extent_mm, strict=True):
                    along = z * (axis[0] * x + axis[1] * y + axis[2]) - float(axis @ self.point)
                    hit &= np.abs(along) <= half
        return np.where(hit, z, np.nan)

    def normal(self, p: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.normal_vector, p.shape)

    def image_box(self, intr: CameraIntrinsics) -> Box | None:
        whole = (-0.5, -0.5, intr.width - 0.5, intr.height - 0.5)
        if self.half_extent_mm is None:
            return whole
        a, b = self.half_extent_mm
        corners = np.array([self.point + sa * a * self.axis1 + sb * b * self.axis2 for sa in (-1, 1) for sb in (-1, 1)])
        box = _project_box(intr, corners)
        return whole if box is None else box  # a plate reaching behind the camera: cast the whole image


SceneObject = Fruit | Leaf | Stem | Backdrop
