"""Geometry of a fruit modelled as a spheroid with a vertical axis, seen by a pinhole camera.

Two facts the seed methods leave out, and which this module gets right:

* A depth camera sees the fruit's front surface, about one horizontal radius nearer than its centre,
  so a size computed at the sampled depth is short by about r / Z, and so is the reported Z.
* The silhouette of a round object off the optical axis is wider in pixels than w * f / Z (the
  perspective of the tangent cone), so the thin-lens width w_px * Z / f grows towards the image edge.
  Measured as the angle between the rays through the silhouette's edges, the size is
  2 * D * sin(angle / 2) at the distance D to the centre, wherever the fruit is in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsize.types import CameraIntrinsics, Detections, Frame


def pixel_rays(intr: CameraIntrinsics, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) through pixels (intrinsics coordinates; lens distortion ignored)."""
    r = np.stack([(np.asarray(u, float) - intr.cx) / intr.fx, (np.asarray(v, float) - intr.cy) / intr.fy,
                  np.ones(np.shape(u))], axis=-1)
    return r / np.linalg.norm(r, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Silhouette:
    """Angular extent of each box: the ray to its centre and the half-angles it spans across and down."""

    direction: np.ndarray  # (N, 3) unit ray to the box centre
    half_angle_w: np.ndarray  # (N,) radians
    half_angle_h: np.ndarray  # (N,)

    def semi_axes(self, distance_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal and vertical semi-axes (mm) of a fruit whose centre is `distance_mm` away."""
        d = np.asarray(distance_mm, float)
        return d * np.sin(self.half_angle_w), d * np.sin(self.half_angle_h)


def silhouette(intr: CameraIntrinsics, xyxy: np.ndarray) -> Silhouette:
    """Angular extent of boxes given in pixel-edge coordinates (x2 - x1 is the width in pixels)."""
    xyxy = np.asarray(xyxy, float).reshape(-1, 4)
    # Edge coordinate e is intrinsics coordinate e - 0.5; the box's outer edges bound the silhouette.
    x1, y1, x2, y2 = (xyxy[:, i] - 0.5 for i in range(4))
    uc, vc = (x1 + x2) / 2, (y1 + y2) / 2
    left, right = pixel_rays(intr, x1, vc), pixel_rays(intr, x2, vc)
    top, bottom = pixel_rays(intr, uc, y1), pixel_rays(intr, uc, y2)
    # The centre is on the bisector of the edge rays, not on the ray through the box's middle pixel:
    # off the axis perspective stretches the far side of the silhouette more than the near side.
    u_mid = intr.cx + intr.fx * np.tan((np.arctan((x1 - intr.cx) / intr.fx) + np.arctan((x2 - intr.cx) / intr.fx)) / 2)
    v_mid = intr.cy + intr.fy * np.tan((np.arctan((y1 - intr.cy) / intr.fy) + np.arctan((y2 - intr.cy) / intr.fy)) / 2)
    centre = pixel_rays(intr, u_mid, v_mid)

    def half_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)) / 2

    return Silhouette(centre, half_angle(left, right), half_angle(top, bottom))


def centre_from_front(front_z_mm: np.ndarray, sil: Silhouette) -> np.ndarray:
    """Distance to the centre of a spheroid whose front surface is at depth `front_z_mm` (along z).

    The centre lies one horizontal semi-axis behind the front point on the ray to the box centre; the
    semi-axis itself depends on the distance, so the fixed point D = z_front / dir_z + D sin(a_w) is
    solved in closed form: D = (z_front / dir_z) / (1 - sin(a_w)).
    """
    along = np.asarray(front_z_mm, float) / sil.direction[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return along / (1.0 - np.sin(sil.half_angle_w))


def lateral_frame(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors across (horizontal, nearest to the camera's x) and down, perpendicular to a ray."""
    dx, dy, dz = direction
    ex = np.array([1.0 - dx * dx, -dx * dy, -dx * dz])
    ex /= np.sqrt(ex @ ex)
    ey = np.array([dy * ex[2] - dz * ex[1], dz * ex[0] - dx * ex[2], dx * ex[1] - dy * ex[0]])  # d x ex
    return ex, ey


CONTINUES_MM = 6.0  # per step outwards: less than this is the same surface running on
MAX_CONTINUING = 0.3
MIN_COMPLETABLE = 0.6
CONTINUES_STEPS = 2  # steps of step_px: past a stereo camera's fattened edge (a pixel or two)


@dataclass(frozen=True)
class CompletedSilhouettes:
    """Boxes (pixel-edge coordinates) of each fruit's whole silhouette, and which were partly hidden."""

    xyxy: np.ndarray  # (N, 4)
    occluded: np.ndarray  # (N,) bool: part of the outline was hidden (nearer object, image border) or runs on
    completed: np.ndarray  # (N,) bool: the hidden part was filled in from an ellipse through the rest
    continuing_fraction: np.ndarray  # (N,) share of the outline where the surface runs on past it
    visible_fraction: np.ndarray  # (N,) share of the outline where the fruit really ends (1: none hidden or running on)

    @property
    def partial(self) -> np.ndarray:
        """The mask stands for only part of the fruit: hidden and not completed, completed from an ellipse
        through less than MIN_COMPLETABLE of the outline (a guess), or a patch of a surface that runs on
        past MAX_CONTINUING of its outline and could not be completed."""
        guessed = self.occluded & (~self.completed | (self.visible_fraction < MIN_COMPLETABLE))
        return guessed | ((self.continuing_fraction > MAX_CONTINUING) & ~self.completed)


def _outline_edges(
    depth: np.ndarray, mm_per_unit: float, contour: np.ndarray, centroid: np.ndarray, fruit_mm: float,
    tol_mm: float, step_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """For each outline point: is it where the fruit really ends (not where something hides it), and
    does the surface just run on there?

    Just outside a true edge lies something farther away, or no depth at all (the stereo shadow); just
    outside a hidden edge lies something nearer (a leaf, another fruit) or the image border. Where the
    surface runs on at the depth of the outline, the outline may not be the fruit's edge at all: the
    colour gate took a blush patch for the whole fruit.
    """
    h, w = depth.shape
    p = contour.astype(np.float64)
    normal = p - centroid
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    on_border = (p[:, 0] <= 0) | (p[:, 1] <= 0) | (p[:, 0] >= w - 1) | (p[:, 1] >= h - 1)

    # The depth a step in and one to three steps out along each normal, looked up in one go
    # (p + (-s) n is exactly p - s n).
    offsets = (np.array([-1.0, 1.0, 2.0, 3.0]) * step_px)[:, None, None]
    q = np.rint(p + offsets * normal).astype(np.intp)
    rows = np.minimum(np.maximum(q[..., 1], 0), h - 1)
    cols = np.minimum(np.maximum(q[..., 0], 0), w - 1)
    looked_up = depth[rows, cols] * mm_per_unit
    inside = looked_up[0]
    nearer = np.zeros(len(p), bool)
    continues = inside > 0
    # Look a few pixels out, past the mixed pixels at the edge itself. A surface that runs on does so for
    # CONTINUES_STEPS steps; a stereo camera's fattened edge carries the fruit's depth a pixel or two only.
    for step, k in enumerate((1.0, 2.0, 3.0), 1):
        beyond = looked_up[step]
        nearer |= (beyond > 0) & (beyond < fruit_mm - tol_mm)
        if k <= CONTINUES_STEPS:
            continues &= (beyond > 0) & (np.abs(beyond - inside) < k * CONTINUES_MM)
    return ~(on_border | nearer), continues & ~nearer & ~on_border


def complete_silhouettes(
    frame: Frame,
    detections: Detections,
    min_true_fraction: float = 0.9,
    min_fit_points: int = 12,
    step_px: float = 2.0,
) -> CompletedSilhouettes:
    """Whole-fruit boxes from masks whose outline may be partly hidden by nearer things or the border.

    A fully visible outline keeps the mask's box. Otherwise an ellipse is fitted to the outline points
    that are true edges, and its box (never smaller than the visible one) stands for the whole fruit.
    Without masks the detector's boxes are returned unchanged.
    """
    import cv2

    depth, mm_per_unit, focal_px = frame.depth, frame.depth_mm_per_unit, frame.intrinsics.fx
    xyxy = detections.xyxy.copy()
    n = len(detections)
    occluded = np.zeros(n, bool)
    completed = np.zeros(n, bool)
    continuing = np.zeros(n)
    seen_fraction = np.ones(n)
    if detections.mask is None:
        return CompletedSilhouettes(xyxy, occluded, completed, continuing, seen_fraction)
    for i in range(n):
        rows, cols = detections.box_slices(i, depth.shape)
        mask = detections.mask[i][rows, cols]
        if not mask.any():
            continue
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(contours, key=len).reshape(-1, 2) + [cols.start, rows.start]
        inside = depth[rows, cols][mask]
        inside = inside[inside > 0]
        if inside.size == 0 or len(contour) < min_fit_points:
            continue
        fruit_mm = float(np.median(inside)) * mm_per_unit
        radius_mm = fruit_mm * (xyxy[i, 2] - xyxy[i, 0]) / 2 / focal_px
        # The fruit's own surface lies within about a third of a radius in front of its median depth;
        # anything nearer than that just outside the outline is in front of the fruit.
        tol_mm = max(5.0, 0.3 * radius_mm)
        centroid = contour.mean(axis=0)
        true_edge, continues = _outline_edges(depth, mm_per_unit, contour, centroid, fruit_mm, tol_mm, step_px)
        # Where the surface runs on past the outline, the colour gate stopped short of the fruit's edge (its
        # self-shadowed underside, a blush patch): like a hidden edge, that is no point of the silhouette.
        ends = true_edge & ~continues
        continuing[i], seen_fraction[i] = continues.mean(), ends.mean()
        if ends.mean() >= min_true_fraction:
            continue
        occluded[i] = True
        points = contour[ends].astype(np.float32)
        if len(points) < min_fit_points:
            continue
        (cx, cy), (d1, d2), angle = cv2.fitEllipseDirect(points)
        if not (np.isfinite([cx, cy, d1, d2]).all() and d1 > 0 and d2 > 0):
            continue
        t = np.deg2rad(angle)
        ex = np.sqrt((d1 / 2 * np.cos(t)) ** 2 + (d2 / 2 * np.sin(t)) ** 2)
        ey = np.sqrt((d1 / 2 * np.sin(t)) ** 2 + (d2 / 2 * np.cos(t)) ** 2)
        # Contour points are pixel centres; the outline's edge is half a pixel beyond them.
        box = np.array([cx - ex, cy - ey, cx + ex + 1, cy + ey + 1])
        visible = xyxy[i]
        grown = np.array([min(box[0], visible[0]), min(box[1], visible[1]),
                          max(box[2], visible[2]), max(box[3], visible[3])])
        if (grown[2] - grown[0]) > 2.5 * (visible[2] - visible[0]) + 4 or \
           (grown[3] - grown[1]) > 2.5 * (visible[3] - visible[1]) + 4:
            continue  # an ellipse through a short arc: not trustworthy
        xyxy[i] = grown
        completed[i] = True
    return CompletedSilhouettes(xyxy, occluded, completed, continuing, seen_fraction)
