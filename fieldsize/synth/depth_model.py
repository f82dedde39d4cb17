"""A D435-like active-stereo depth model applied to ray-cast true depth, one small function per effect.

The depth camera is the left IR imager; the right imager sits `baseline_mm` along +x, rows are epipolar
lines (rectified pair), and disparity d = fx * B / z in depth pixels. Each effect has its parameter in
`DepthModel`, and setting it to its neutral value turns the effect off (`DepthModel.ideal()` turns all
off), so tests can check each on its own.

Order: the matcher smooths curvature (geometry), edge pixels mix foreground and background, correlated
disparity noise is added, then holes (stereo shadow, left band, specular, dropouts) are cut, the front-glass
offset is subtracted and out-of-range values are dropped. The deterministic steps depend only on the scene
and are done once per camera pose (`prepare`); the random ones are drawn per frame (`measure`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from statistics import NormalDist

import cv2
import numpy as np

from fieldsize.synth.raycast import Roi

_NO_DEPTH = np.inf


@dataclass(frozen=True)
class DepthModel:
    baseline_mm: float = 50.0
    # Stereo noise: sigma_z = z^2 * subpixel / (fx * B), from disparity noise of `subpixel_rms_px`,
    # spatially correlated by a Gaussian of `noise_correlation_px` (then renormalised to that rms).
    subpixel_rms_px: float = 0.08
    noise_correlation_px: float = 1.2
    # The matcher's window averages disparity over a surface, flattening curvature (planes are unchanged).
    matcher_window_px: int = 9
    matcher_smoothing: float = 0.8  # 0 = off, 1 = the window mean
    stereo_shadow: bool = True  # background the right imager cannot see, left of near objects
    left_invalid_band: bool = True  # columns whose match would fall off the right image's left edge
    edge_mixing_probability: float = 0.5  # share of depth-edge pixels given a value between the two sides
    edge_jump_fraction: float = 0.04  # a depth edge: the 3x3 neighbourhood spans more than this fraction of z
    dropout_fraction: float = 0.002  # share of pixels lost in small random blobs
    dropout_blob_px: float = 1.5
    specular_hole_threshold: float = 0.7  # highlight term above which the IR image saturates; > 1 = off
    front_glass_offset_mm: float = 4.2  # reported depth = true z - this (seed 000's D435 correction)
    min_depth_mm: float = 280.0
    max_depth_mm: float = 10000.0

    @classmethod
    def ideal(cls) -> DepthModel:
        """True z in whole millimetres: every effect off."""
        return cls(
            subpixel_rms_px=0.0,
            matcher_smoothing=0.0,
            stereo_shadow=False,
            left_invalid_band=False,
            edge_mixing_probability=0.0,
            dropout_fraction=0.0,
            specular_hole_threshold=math.inf,
            front_glass_offset_mm=0.0,
            min_depth_mm=0.0,
            max_depth_mm=math.inf,
        )

    def noise_sigma_mm(self, z_mm: float | np.ndarray, fx: float) -> float | np.ndarray:
        return np.asarray(z_mm) ** 2 * self.subpixel_rms_px / (fx * self.baseline_mm)

    def to_dict(self) -> dict[str, float | int | bool | None]:
        return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(self).items()}


def _disparity(z: np.ndarray, fx: float, baseline_mm: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(np.isfinite(z), fx * baseline_mm / z, 0.0)


def smooth_like_matcher(z: np.ndarray, ids: np.ndarray, rois: dict[int, Roi], window: int, weight: float) -> np.ndarray:
    """Blend each object's disparity towards its mean over the matcher window (within that object only).

    Averaging disparity leaves planes exactly as they are (disparity is affine over a plane), so only the
    objects in `rois` (the curved and small ones; not the backdrops) need it.
    """
    if window <= 1 or weight <= 0 or not rois:
        return z
    h, w = z.shape
    pad = window // 2
    out = z.copy()
    inv = np.where(np.isfinite(z), 1.0 / z, 0.0)
    for index, (rows, cols) in rois.items():
        block = (slice(max(rows.start - pad, 0), min(rows.stop + pad, h)),
                 slice(max(cols.start - pad, 0), min(cols.stop + pad, w)))
        mine = (ids[block] == index).astype(np.float64)
        if not mine.any():
            continue
        k = (window, window)
        total = cv2.boxFilter(inv[block] * mine, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
        count = cv2.boxFilter(mine, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
        m = mine > 0
        blended = (1.0 - weight) * inv[block][m] + weight * total[m] / count[m]
        out[block][m] = 1.0 / blended
    return out


def stereo_shadow(z: np.ndarray, fx: float, baseline_mm: float) -> np.ndarray:
    """Pixels hidden from the right imager by something nearer on their right (the band left of near objects).

    A left pixel u maps to u - d in the right image; some pixel further right that maps left of that is
    nearer along the same right ray, so the right imager sees it instead. The band is fx*B*(1/z_near - 1/z_far) wide.
    """
    h, w = z.shape
    right_u = np.arange(w, dtype=np.float64)[None, :] - _disparity(z, fx, baseline_mm)
    running = np.minimum.accumulate(right_u[:, ::-1], axis=1)[:, ::-1]
    min_to_the_right = np.concatenate([running[:, 1:], np.full((h, 1), np.inf)], axis=1)
    return np.isfinite(z) & (min_to_the_right < right_u - 0.25)


def left_band(z: np.ndarray, fx: float, baseline_mm: float) -> np.ndarray:
    """Pixels whose match would lie left of the right image: the D4xx's invalid band at the left edge."""
    u = np.arange(z.shape[1], dtype=np.float64)[None, :]
    return np.isfinite(z) & (u - _disparity(z, fx, baseline_mm) < -0.5)


def depth_edges(z: np.ndarray, jump_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge mask, nearest z, farthest z) over each pixel's 3x3 neighbourhood, at discontinuities."""
    finite = np.isfinite(z)
    kernel = np.ones((3, 3), np.uint8)
    near = cv2.erode(np.where(finite, z, 1e9), kernel)
    far = cv2.dilate(np.where(finite, z, 0.0), kernel)
    edge = finite & (far - near > jump_fraction * near)
    return edge, near, far


def mix_edges(z: np.ndarray, edges: tuple[np.ndarray, np.ndarray, np.ndarray], probability: float,
              rng: np.random.Generator) -> np.ndarray:
    """Give a random share of edge pixels a depth between the near and far side (mixed or flying pixels)."""
    edge, near, far = edges
    if probability <= 0 or not edge.any():
        return z
    idx = np.flatnonzero(edge)
    idx = idx[rng.random(idx.size) < probability]
    alpha = rng.uniform(0.1, 0.9, idx.size)
    out = z.copy()
    out.flat[idx] = near.flat[idx] + alpha * (far.flat[idx] - near.flat[idx])
    return out


def _gaussian_noise(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float) -> np.ndarray:
    """Spatially correlated unit-variance noise: blurred white noise divided by the blur's gain."""
    white = rng.standard_normal(shape, dtype=np.float32)
    if sigma_px <= 0:
        return white
    size = 2 * int(math.ceil(3 * sigma_px)) + 1
    k = cv2.getGaussianKernel(size, sigma_px, cv2.CV_64F)
    blurred = cv2.sepFilter2D(white, -1, k, k, borderType=cv2.BORDER_REFLECT_101)
    return blurred / np.float32(np.sum(k * k))  # std of a separable blur of unit white noise = sum(k^2)


def add_disparity_noise(z: np.ndarray, fx: float, baseline_mm: float, rms_px: float, correlation_px: float,
                        rng: np.random.Generator) -> np.ndarray:
    if rms_px <= 0:
        return z
    d = _disparity(z, fx, baseline_mm)
    noisy = d + rms_px * _gaussian_noise(rng, z.shape, correlation_px)
    with np.errstate(divide="ignore"):
        return np.where((d > 0) & (noisy > 0), fx * baseline_mm / noisy, _NO_DEPTH)


def dropouts(shape: tuple[int, int], fraction: float, blob_px: float, rng: np.random.Generator) -> np.ndarray:
    """Small random blobs covering about `fraction` of the image (threshold of a smooth Gaussian field)."""
    if fraction <= 0:
        return np.zeros(shape, bool)
    field = _gaussian_noise(rng, shape, blob_px)
    return field > NormalDist().inv_cdf(1.0 - fraction)


def specular_holes(specular: np.ndarray, threshold: float) -> np.ndarray:
    return specular > threshold


def to_depth_units(z: np.ndarray, holes: np.ndarray, glass_offset_mm: float, min_mm: float, max_mm: float,
                   depth_scale_m: float) -> np.ndarray:
    """Reported depth (true z less the front-glass offset) as uint16 units; 0 for holes and out of range."""
    reported = z - glass_offset_mm
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(reported) & ~holes & (reported >= min_mm) & (reported <= max_mm)
    units = np.zeros(z.shape, np.uint16)
    units[valid] = np.clip(np.rint(reported[valid] / (depth_scale_m * 1000.0)), 1, 65535).astype(np.uint16)
    return units


@dataclass(frozen=True, eq=False)
class PreparedDepth:
    """The deterministic part of the model for one view: smoothed z, fixed holes and the depth edges."""

    z: np.ndarray
    holes: np.ndarray
    edges: tuple[np.ndarray, np.ndarray, np.ndarray]


def prepare(model: DepthModel, z_true: np.ndarray, ids: np.ndarray, curved_rois: dict[int, Roi],
            specular: np.ndarray, fx: float) -> PreparedDepth:
    z = smooth_like_matcher(z_true, ids, curved_rois, model.matcher_window_px, model.matcher_smoothing)
    holes = specular_holes(specular, model.specular_hole_threshold)
    if model.stereo_shadow:
        holes |= stereo_shadow(z_true, fx, model.baseline_mm)
    if model.left_invalid_band:
        holes |= left_band(z_true, fx, model.baseline_mm)
    edges = depth_edges(z, model.edge_jump_fraction)
    return PreparedDepth(z, holes, edges)


def measure(model: DepthModel, prepared: PreparedDepth, fx: float, depth_scale_m: float,
            rng: np.random.Generator) -> np.ndarray:
    """One frame of raw depth (uint16 units of `depth_scale_m` metres) from the prepared view."""
    z = mix_edges(prepared.z, prepared.edges, model.edge_mixing_probability, rng)
    z = add_disparity_noise(z, fx, model.baseline_mm, model.subpixel_rms_px, model.noise_correlation_px, rng)
    holes = prepared.holes | dropouts(z.shape, model.dropout_fraction, model.dropout_blob_px, rng)
    return to_depth_units(z, holes, model.front_glass_offset_mm, model.min_depth_mm, model.max_depth_mm,
                          depth_scale_m)
