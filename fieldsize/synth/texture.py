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


# Brown, low-chroma natural backgrounds (display RGB): what a naive HSV fruit detector takes for fruit.
SOIL_RGB = (0.43, 0.29, 0.18)  # about (110, 75, 45)
SAND_RGB = (0.75, 0.63, 0.47)  # about (190, 160, 120)
DEAD_LEAF_RGB = (0.55, 0.35, 0.16)  # about (140, 90, 40)
BARK_RGB = (0.36, 0.26, 0.18)  # about (92, 66, 46)


def _tinted(rng: np.random.Generator, base: tuple[float, float, float], spread: float, count: int) -> np.ndarray:
    """`count` colours around `base`: a brightness factor each and a little independent channel noise."""
    return np.clip(np.asarray(base) * rng.uniform(1 - spread, 1 + spread, (count, 1))
                   + rng.normal(0.0, 0.02, (count, 3)), 0.02, 0.95)


def _modulated(img: np.ndarray, rng: np.random.Generator, amount: float,
               octaves: list[tuple[int, float]]) -> np.ndarray:
    h, w = img.shape[:2]
    return img * np.clip(1.0 + amount * value_noise(rng, (h, w), octaves), 0.3, 1.8)[..., None]


def _texture(img: np.ndarray, size_mm: tuple[float, float], mm_per_px: float) -> PlaneTexture:
    return PlaneTexture(np.clip(img, 0, 1).astype(np.float32), (-size_mm[0] / 2, -size_mm[1] / 2), mm_per_px)


def brown_soil(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 3.0) -> PlaneTexture:
    """Bare tilled soil, no grass: dark desaturated orange-brown clods, darker furrows and pale stones."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    base = _tinted(rng, SOIL_RGB, 0.12, 1)[0]
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    img = _modulated(img, rng, 0.25, [(50, 1.0), (12, 0.7), (3, 0.5)])
    clods = w * h // 300
    for colour, (x, y), r in zip(_tinted(rng, SOIL_RGB, 0.3, clods), rng.uniform((0, 0), (w, h), (clods, 2)),
                                 rng.integers(1, 5, clods)):
        cv2.circle(img, (int(x), int(y)), int(r), tuple(float(c) for c in colour), -1, cv2.LINE_AA)
    for _ in range(w * h // 2500):  # stones
        x, y = rng.uniform((0, 0), (w, h))
        grey = float(rng.uniform(0.4, 0.65))
        cv2.circle(img, (int(x), int(y)), int(rng.integers(1, 4)), (grey, grey * 0.93, grey * 0.85), -1, cv2.LINE_AA)
    return _texture(cv2.GaussianBlur(img, (0, 0), 0.6), size_mm, mm_per_px)


def sand(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 3.0) -> PlaneTexture:
    """Pale dry sand with wind ripples and darker grains."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    img = np.empty((h, w, 3), np.float32)
    img[:] = _tinted(rng, SAND_RGB, 0.08, 1)[0]
    yy = np.arange(h, dtype=np.float32)[:, None]
    xx = np.arange(w, dtype=np.float32)[None, :]
    wobble = 8.0 * value_noise(rng, (h, w), [(80, 1.0)])
    ripples = 1.0 + 0.06 * np.sin(2 * np.pi * (yy + 0.2 * xx + wobble) / rng.uniform(12.0, 25.0))
    img = _modulated(img * ripples[..., None], rng, 0.1, [(40, 1.0), (4, 0.6), (1, 0.5)])
    return _texture(img, size_mm, mm_per_px)


def dead_leaves(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 2.5) -> PlaneTexture:
    """Leaf litter: overlapping leaf-shaped blobs in browns, tans and rust over dark soil gaps."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.20, 0.14, 0.09)
    leaf_px = 65.0 / mm_per_px
    count = int(1.6 * w * h / (leaf_px * leaf_px * 0.5))
    palette = np.array([DEAD_LEAF_RGB, (0.62, 0.45, 0.25), (0.45, 0.26, 0.12), (0.58, 0.30, 0.12), (0.40, 0.32, 0.20)])
    picks = palette[rng.integers(0, len(palette), count)]
    colours = np.clip(picks * rng.uniform(0.75, 1.2, (count, 1)) + rng.normal(0, 0.025, (count, 3)), 0.02, 0.95)
    centres = rng.uniform((0, 0), (w, h), size=(count, 2))
    axes = rng.uniform(0.4, 1.1, size=(count, 1)) * leaf_px * np.array([1.0, 0.5])
    for (cx, cy), (a, b), angle, colour in zip(centres, axes, rng.uniform(0, 180, count), colours, strict=True):
        cv2.ellipse(img, (int(cx), int(cy)), (max(int(a), 1), max(int(b), 1)), float(angle), 0, 360,
                    tuple(float(c) for c in colour), -1, cv2.LINE_AA)
    img = _modulated(img, rng, 0.18, [(60, 1.0), (10, 0.5)])
    return _texture(cv2.GaussianBlur(img, (0, 0), 0.7), size_mm, mm_per_px)


def bark(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 3.0) -> PlaneTexture:
    """Tree bark or a weathered plank wall: vertical fibres and fissures in grey-brown."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    img = np.empty((h, w, 3), np.float32)
    img[:] = _tinted(rng, BARK_RGB, 0.15, 1)[0]
    fibres = value_noise(rng, (h // 16 + 1, w), [(3, 1.0), (1, 0.5)])
    fibres = cv2.resize(fibres, (w, h), interpolation=cv2.INTER_LINEAR)
    img = img * np.clip(1.0 + 0.22 * fibres, 0.3, 1.8)[..., None]
    fissures = value_noise(rng, (h // 10 + 1, w), [(6, 1.0)])
    fissures = cv2.resize(fissures, (w, h), interpolation=cv2.INTER_LINEAR)
    img = np.where((fissures > 1.6)[..., None], img * 0.45, img)
    return _texture(_modulated(img, rng, 0.15, [(70, 1.0)]), size_mm, mm_per_px)


def sky(rng: np.random.Generator, size_mm: tuple[float, float], mm_per_px: float = 40.0) -> PlaneTexture:
    """A blue sky brightening towards the horizon (the bottom) with soft white clouds."""
    w, h = int(size_mm[0] / mm_per_px), int(size_mm[1] / mm_per_px)
    t = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None, None]
    top, horizon = np.array([0.35, 0.55, 0.90], np.float32), np.array([0.75, 0.84, 0.95], np.float32)
    img = np.broadcast_to(top + t * (horizon - top), (h, w, 3)).copy()
    clouds = np.clip(value_noise(rng, (h, w), [(60, 1.0), (20, 0.5), (6, 0.25)]) - rng.uniform(0.3, 1.2), 0.0, 1.0)
    img += clouds[..., None] * (np.array([0.95, 0.95, 0.96], np.float32) - img)
    return _texture(img, size_mm, mm_per_px)


def painted(rng: np.random.Generator, size_mm: tuple[float, float], colour: tuple[float, float, float],
            mm_per_px: float = 4.0) -> PlaneTexture:
    """A flat painted surface (a crate, a board, a tarp): one fruit-like colour with faint wear."""
    w, h = max(int(size_mm[0] / mm_per_px), 2), max(int(size_mm[1] / mm_per_px), 2)
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    return _texture(_modulated(img, rng, 0.05, [(12, 1.0), (2, 0.3)]), size_mm, mm_per_px)
