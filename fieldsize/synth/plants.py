"""Makers of plant parts with natural variation: tomato fruit by ripeness stage, leaves, stems; placement tests."""

from __future__ import annotations

import math

import numpy as np

from fieldsize.synth.objects import Fruit, Leaf, Stem

# Ripeness stage -> (skin albedo, blush albedo, blush amount), display RGB.
STAGES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float]] = {
    "green": ((0.36, 0.55, 0.19), (0.45, 0.60, 0.22), 0.0),
    "breaker": ((0.60, 0.62, 0.25), (0.86, 0.50, 0.30), 0.35),
    "half_ripe": ((0.88, 0.48, 0.14), (0.80, 0.20, 0.09), 0.45),
    "ripe": ((0.74, 0.12, 0.07), (0.60, 0.08, 0.05), 0.3),
}
TOMATO_HEIGHT_MM = (45.0, 70.0)
TOMATO_WIDTH_MM = (50.0, 80.0)
STEM_GREEN = np.array([0.30, 0.44, 0.17])


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _jitter(rng: np.random.Generator, colour: tuple[float, float, float], spread: float) -> tuple[float, float, float]:
    c = np.clip(np.asarray(colour) * rng.uniform(1 - spread, 1 + spread) + rng.normal(0, 0.015, 3), 0.0, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]))


def choose_stage(rng: np.random.Generator, weights: dict[str, float]) -> str:
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def make_tomato(rng: np.random.Generator, fruit_id: int, center: np.ndarray, ripeness: str,
                height_mm: float | None = None, width_mm: float | None = None) -> Fruit:
    skin, blush, amount = STAGES[ripeness]
    directions = np.array([random_unit(rng) for _ in range(5)]) * rng.uniform(2.5, 7.0, (5, 1))
    return Fruit(
        fruit_id=fruit_id,
        center=np.asarray(center, dtype=np.float64),
        height_mm=float(height_mm if height_mm is not None else rng.uniform(*TOMATO_HEIGHT_MM)),
        width_mm=float(width_mm if width_mm is not None else rng.uniform(*TOMATO_WIDTH_MM)),
        ripeness=ripeness,
        albedo=_jitter(rng, skin, 0.08),
        blush=_jitter(rng, blush, 0.08),
        blush_direction=random_unit(rng),
        blush_amount=amount * rng.uniform(0.6, 1.4) if amount else 0.0,
        waves=np.concatenate([directions, rng.uniform(0, 2 * np.pi, (5, 1))], axis=1),
    )


def tilted_normal(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """A unit normal within `max_tilt_deg` of facing the camera (-z), at a random azimuth."""
    tilt = math.radians(rng.uniform(0, max_tilt_deg))
    azimuth = rng.uniform(0, 2 * np.pi)
    return np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)])


def make_leaf(rng: np.random.Generator, center: np.ndarray, max_tilt_deg: float = 60.0,
              half_length: float | None = None) -> Leaf:
    n = tilted_normal(rng, max_tilt_deg)
    along = np.cross(n, random_unit(rng))
    length = float(half_length if half_length is not None else rng.uniform(35.0, 80.0))
    green = (rng.uniform(0.16, 0.32), rng.uniform(0.36, 0.58), rng.uniform(0.09, 0.20))
    return Leaf(
        center=np.asarray(center, dtype=np.float64),
        normal_vector=n,
        axis1=along / np.linalg.norm(along),
        half_length=length,
        half_width=length * rng.uniform(0.4, 0.6),
        albedo=(float(green[0]), float(green[1]), float(green[2])),
        lobes=float(rng.uniform(3.0, 7.0)),
        lobe_phase=float(rng.uniform(0, 2 * np.pi)),
    )


def make_stem(rng: np.random.Generator, start: np.ndarray, end: np.ndarray, radius: float) -> Stem:
    colour = np.clip(STEM_GREEN * rng.uniform(0.85, 1.15) + rng.normal(0, 0.02, 3), 0, 1)
    return Stem(np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64), float(radius),
                (float(colour[0]), float(colour[1]), float(colour[2])))


def pedicel(rng: np.random.Generator, fruit: Fruit, attach: np.ndarray | None = None) -> Stem:
    """The short stalk from the top of a fruit up to its truss (or a free end above it)."""
    top = fruit.center - np.array([0.0, fruit.height_mm / 2.0 - 1.0, 0.0])
    if attach is None:
        attach = top + np.array([rng.normal(0, 6), -rng.uniform(12, 25), rng.normal(0, 4)])
    return make_stem(rng, top, attach, rng.uniform(1.4, 2.4))


def clear_of_fruit(center: np.ndarray, reach_mm: float, fruit: list[Fruit], gap_mm: float = 5.0) -> bool:
    """True when a body reaching `reach_mm` around `center` cannot touch any of the fruit."""
    return all(np.linalg.norm(center - f.center) > reach_mm + max(f.radii) + gap_mm for f in fruit)


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    s = float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def circle_overlap(r1: float, r2: float, d: float) -> float:
    """Area of the intersection of two circles of radii r1, r2 whose centres are d apart."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return math.pi * min(r1, r2) ** 2
    a1 = r1 * r1 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    k = 0.5 * math.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2))
    return a1 + a2 - k


def offset_for_coverage(fruit_r: float, cover_r: float, fraction: float) -> float:
    """Centre distance at which a disc of radius cover_r covers `fraction` of a disc of radius fruit_r."""
    lo, hi = abs(fruit_r - cover_r) if cover_r < fruit_r else 0.0, fruit_r + cover_r
    for _ in range(40):
        mid = (lo + hi) / 2
        if circle_overlap(fruit_r, cover_r, mid) / (math.pi * fruit_r**2) > fraction:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2
