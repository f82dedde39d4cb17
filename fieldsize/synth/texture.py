"""Procedural textures: fractal value noise and the albedo maps of backdrops (foliage, plain board, speckle target)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], octaves: list[tuple[int, float]]) -> np.ndarray:
    """Sum of smoothly upsampled random grids, one per (cell size px, weight); zero mean, unit std, float32."""
    h, w = shape
    total = np.zeros(shape, np.float32)
    for cell, weight in octaves:
        gh, gw = h // cell + 2, w // cell + 2
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        up = cv2.resize(grid, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
        total += weight * up[:h, :w]
    total -= total.mean()
    return total / max(float(total.std()), 1e-6)


@dataclass(frozen=True, eq=False)
class PlaneTexture:
    """An albedo image laid on a plane: pixel (0, 0) at plane coordinates `origin_mm`, mirrored beyond its edges."""

    image: np.ndarray  # (h, w, 3) or grey (h, w), float32 in 0..1
    origin_mm: tuple[float, float]
    mm_per_px: float

    def sample(self, s1_mm: np.ndarray, s2_mm: np.ndarray) -> np.ndarray:
        """Albedo (..., 3) at plane coordinates (2-D arrays of the same shape)."""
        map_x = ((s1_mm - self.origin_mm[0]) / self.mm_per_px).astype(np.float32)
        map_y = ((s2_mm - self.origin_mm[1]) / self.mm_per_px).astype(np.float32)
        out = cv2.remap(self.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        return np.repeat(out[..., None], 3, axis=-1) if out.ndim == 2 else out


def foliage(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 2.0) -> PlaneTexture:
    """Far foliage: overlapping leaf-shaped blobs in many greens over dark gaps, stems and a little soil brown."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.10, 0.09, 0.05)
    leaf_px = 45.0 / mm_per_px
    count = int(2.2 * w * h / (leaf_px * leaf_px * 0.5))
    centres = rng.uniform((0, 0), (w, h), size=(count, 2))
    axes = rng.uniform(0.5, 1.2, size=(count, 1)) * leaf_px * np.array([1.0, 0.45])
    angles = rng.uniform(0, 180, size=count)
    greens = np.clip(
        np.array([0.20, 0.42, 0.14]) * rng.uniform(0.55, 1.35, size=(count, 1))
        + rng.normal(0.0, 0.03, size=(count, 3)),
        0.02,
        0.9,
    )
    for (cx, cy), (a, b), angle, colour in zip(centres, axes, angles, greens, strict=True):
        cv2.ellipse(img, (int(cx), int(cy)), (max(int(a), 1), max(int(b), 1)), float(angle), 0, 360,
                    tuple(float(c) for c in colour), -1, cv2.LINE_AA)
    for _ in range(max(1, w // 60)):  # a few stems
        x0 = rng.uniform(0, w)
        x1 = x0 + rng.normal(0, 20)
        cv2.line(img, (int(x0), 0), (int(x1), h), (0.22, 0.30, 0.12), max(1, int(5 / mm_per_px)), cv2.LINE_AA)
    shade = 1.0 + 0.25 * value_noise(rng, (h, w), [(64, 1.0), (16, 0.5)])
    img *= np.clip(shade, 0.4, 1.6)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return PlaneTexture(np.clip(img, 0, 1), (-size_mm[0] / 2, -size_mm[1] / 2), mm_per_px)


def plain_board(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 4.0) -> PlaneTexture:
    """A matte light-grey board with faint low-frequency blotches."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    base = np.array([0.78, 0.77, 0.74], np.float32)
    blotch = 1.0 + 0.03 * value_noise(rng, (h, w), [(48, 1.0), (12, 0.4)])
    img = base[None, None, :] * blotch[..., None]
    return PlaneTexture(np.clip(img, 0, 1), (-size_mm[0] / 2, -size_mm[1] / 2), mm_per_px)


def speckle_target(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 1.0) -> PlaneTexture:
    """A depth-calibration target: high-contrast random speckle at several scales (like Intel's textured target)."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    n = value_noise(rng, (h, w), [(16, 1.0), (7, 0.8), (4, 0.4)])
    grey = cv2.GaussianBlur(np.where(n > 0.0, 0.85, 0.12).astype(np.float32), (0, 0), 1.0)
    return PlaneTexture(grey, (-size_mm[0] / 2, -size_mm[1] / 2), mm_per_px)


def charuco_plate(squares: tuple[int, int], square_mm: float, marker_mm: float, dictionary: str,
                  margin_mm: float, mm_per_px: float = 0.5) -> PlaneTexture:
    """A printed ChArUco board (OpenCV's own image of it) on a white plate `margin_mm` wider on each side.

    Plane coordinates are centred on the plate; texel i covers [i, i + 1) * mm_per_px from its edge, so
    the board's corners fall exactly where OpenCV's object points put them.
    """
    from cv2 import aruco

    board = aruco.CharucoBoard(squares, square_mm, marker_mm, aruco.getPredefinedDictionary(getattr(aruco, dictionary)))
    board_px = (round(squares[0] * square_mm / mm_per_px), round(squares[1] * square_mm / mm_per_px))
    margin_px = round(margin_mm / mm_per_px)
    printed = board.generateImage(board_px, marginSize=0, borderBits=1)
    plate = cv2.copyMakeBorder(printed, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)
    ink, paper = 0.06, 0.86
    grey = (ink + (paper - ink) * (plate.astype(np.float32) / 255.0)).astype(np.float32)
    grey = cv2.GaussianBlur(grey, (0, 0), 0.6)  # print and texel softness; keeps far views from aliasing
    h, w = grey.shape
    return PlaneTexture(grey, (-w * mm_per_px / 2 + mm_per_px / 2, -h * mm_per_px / 2 + mm_per_px / 2), mm_per_px)


def soil(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 4.0) -> PlaneTexture:
    """Bare brown soil with clods and pebbles, sparse grass tufts: the ground under a mounted camera."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    clods = value_noise(rng, (h, w), [(40, 1.0), (10, 0.6), (3, 0.5)])
    img = np.array([0.36, 0.27, 0.18], np.float32)[None, None, :] * np.clip(1.0 + 0.22 * clods, 0.4, 1.6)[..., None]
    for _ in range(int(w * h / 400)):  # pebbles
        x, y = rng.uniform((0, 0), (w, h))
        grey = float(rng.uniform(0.35, 0.6))
        cv2.circle(img, (int(x), int(y)), int(rng.integers(1, 3)), (grey, grey * 0.95, grey * 0.88), -1, cv2.LINE_AA)
    for _ in range(int(w * h / 900)):  # grass tufts: a few blades from one point
        x, y = rng.uniform((0, 0), (w, h))
        green = tuple(float(c) for c in np.array([0.22, 0.42, 0.12]) * rng.uniform(0.6, 1.3))
        for angle in rng.uniform(-0.6, 0.6, int(rng.integers(3, 7))):
            length = rng.uniform(6.0, 16.0)
            tip = (int(x + length * np.sin(angle)), int(y - length * np.cos(angle)))
            cv2.line(img, (int(x), int(y)), tip, green, 1, cv2.LINE_AA)
    return PlaneTexture(np.clip(img, 0, 1), (-size_mm[0] / 2, -size_mm[1] / 2), mm_per_px)
