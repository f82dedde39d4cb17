"""Registration check: do the edges of the registered depth lie on the colour image's edges?

A wrong `depth_to_color` (a negated translation, the inverse transform, images mirrored or not) puts
depth tens of pixels beside the fruit and nothing else shows it. This finds the 2-D pixel shift that
best lays depth discontinuities onto colour edges (colour = depth + shift), coarse to fine, and where
the source can give the depth before registration (`raw_depth(index)`), re-registers it with variants
of the extrinsic to name one that fits better.

Agreement is the mean colour-edge strength (gradient magnitude, saturated) under the shifted depth
edges over its mean where there is depth: 1 is chance, a well registered frame scores well above it.
Where several shifts fit as well (edges beside holes fit anywhere across them), the smallest is taken:
the shift reported is the least the edges demand.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from fieldsize.geometry import register_depth
from fieldsize.types import CameraIntrinsics, Extrinsics, Frame

MAX_SHIFT_PX = 128  # a 2x52 mm sign error is about 75 px at 1.5 m for a 1080p colour camera, 110 px at 1 m
COARSE_RADIUS_PX = 16  # the full search at the coarsest level; each finer level searches +-2 around it
MIN_EDGE_PX = 200  # fewer depth-edge pixels (or 0.05% of the image, if more) than this: not measurable
MIN_EDGE_FRACTION = 0.0005
MIN_LIFT = 1.25  # best agreement below this: the edges agree nowhere, not measurable
MIN_STEP_MM = 30.0  # a depth discontinuity: a step of more than this ...
REL_STEP = 0.03  # ... and of this fraction of the depth (Kinect v2 noise and slanted surfaces stay below)
GAP_PX = 12  # ... also across a hole up to this wide, and an edge beside a hole fits anywhere across it
MIN_WARN_PX = 3.0  # shifts up to this (or one depth pixel as seen in colour, if larger) are edge quantisation
BETTER_MARGIN = 1.15  # a variant fits better when its agreement as registered beats the given's by this
TIE = 0.02  # scores within this fraction of the best count as fitting as well
MAX_POINTS = 6000  # depth-edge pixels scored per level (strided), to keep the search cheap
CHECK_FIRST = 3  # frames checked at the start ...
CHECK_EVERY = 300  # ... and then every this many (a calibration error stays; a scene may turn measurable)


@dataclass(frozen=True)
class Shift:
    """Where the colour edges lie relative to the depth edges of one frame."""

    dx_px: int
    dy_px: int
    agreement: float  # at the best shift, over chance
    agreement_at_zero: float  # as registered
    edge_px: int  # depth-edge pixels found
    median_depth_mm: float  # at the depth edges
    measurable: bool
    reason: str = ""

    @property
    def magnitude_px(self) -> float:
        return math.hypot(self.dx_px, self.dy_px)


def colour_edges(color: np.ndarray) -> np.ndarray:
    """Gradient magnitude of the grey image, float32 in 0..1 (saturated at the median of real edges)."""
    gray = cv2.GaussianBlur(cv2.cvtColor(color, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.0)
    g = cv2.magnitude(cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1))
    strong = g[::2, ::2]
    strong = strong[strong > 8.0]  # a 1-level step in 8-bit grey gives about 4 through Sobel: ignore noise
    if strong.size == 0:
        return np.zeros_like(g)
    return np.minimum(g / float(np.median(strong)), 1.0)


def depth_edges(depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The near side of each depth discontinuity (a silhouette): a pixel with depth next to a farther one
    or to a hole, with a farther one within GAP_PX (ToF cameras and registration leave holes there).

    Also, for the edges beside a hole, the unit normal towards the hole (x, y; 0 elsewhere): the true
    silhouette lies somewhere across that hole (ToF drops the pixels of a silhouette), not at the edge.
    """
    d = depth_mm.astype(np.float32)
    # Thin holes (1-2 px) are gaps between splatted footprints, not edges: fill them with the nearest
    # neighbour, as the z-buffer would.
    hole = d <= 0
    thin = hole & (cv2.morphologyEx((~hole).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0)
    if thin.any():
        nearest = cv2.erode(np.where(hole, np.float32(np.inf), d), np.ones((3, 3), np.uint8))
        d = np.where(thin & np.isfinite(nearest), nearest, d)
    step = np.maximum(MIN_STEP_MM, REL_STEP * d)
    near3 = cv2.dilate(d, np.ones((3, 3), np.uint8)) - d > step  # holes (0) never win a max
    hole3 = cv2.dilate((d <= 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    across = cv2.dilate(d, np.ones((2 * GAP_PX + 1, 2 * GAP_PX + 1), np.uint8)) - d > step
    edges = (d > 0) & (near3 | (hole3 & across))
    beside_hole = edges & hole3 & ~near3
    soft = cv2.GaussianBlur((d <= 0).astype(np.float32), (0, 0), 2.0)
    gx, gy = cv2.Sobel(soft, cv2.CV_32F, 1, 0), cv2.Sobel(soft, cv2.CV_32F, 0, 1)
    norm = np.maximum(np.hypot(gx, gy), 1e-6)
    normal = np.where(beside_hole[..., None], np.stack([gx / norm, gy / norm], axis=-1), 0.0).astype(np.float32)
    return edges, normal


def _scores(c: np.ndarray, pts: np.ndarray, weights: np.ndarray, reach: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Mean colour edge under the shifted points, each taking the best of its reach (N, K, 2 offsets)."""
    h, w = c.shape
    x = pts[None, :, None, 0] + shifts[:, None, None, 0] + reach[None, :, :, 0]
    y = pts[None, :, None, 1] + shifts[:, None, None, 1] + reach[None, :, :, 1]
    inside = (x[..., 0] >= 0) & (x[..., 0] < w) & (y[..., 0] >= 0) & (y[..., 0] < h)
    vals = c[np.clip(y, 0, h - 1), np.clip(x, 0, w - 1)].max(axis=2) * inside * weights[None, :]
    total = (inside * weights[None, :]).sum(axis=1)
    return np.where(total > 0, vals.sum(axis=1) / np.maximum(total, 1e-9), 0.0)


def _grid(cx: int, cy: int, radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return np.stack(np.meshgrid(cx + r, cy + r), axis=-1).reshape(-1, 2)


def _points(edges: np.ndarray, normal: np.ndarray, gap: float, most: int = MAX_POINTS,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge pixels (strided to `most`), their weights, and their reach: 0 to `gap` px along the normal."""
    ys, xs = np.nonzero(edges > 0)
    step = max(1, xs.size // most)
    xs, ys = xs[::step], ys[::step]
    n = normal[ys, xs]
    n = n / np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-6)[:, None] * (np.hypot(n[:, 0], n[:, 1]) > 0.1)[:, None]
    steps = np.arange(math.ceil(gap) + 1)
    reach = np.round(n[:, None, :] * steps[None, :, None]).astype(np.int64)
    return np.stack([xs, ys], axis=1), edges[ys, xs].astype(np.float64), reach


def estimate_shift(color: np.ndarray, depth_mm: np.ndarray, max_shift_px: int = MAX_SHIFT_PX) -> Shift:
    """The shift (dx, dy) within +-max_shift_px that lays the depth edges of `depth_mm` (registered to
    `color`, 0 = no depth) onto the colour edges, coarse to fine."""
    valid = depth_mm > 0
    edges, normal = depth_edges(depth_mm)
    n_edges = int(edges.sum())
    # the depth the edges (the fruit's silhouettes) are at, for the shift in mm
    median = float(np.median(depth_mm[edges])) if n_edges else math.nan
    c = colour_edges(color)
    chance = float(c[valid].mean()) if valid.any() else 0.0

    def result(dx: int, dy: int, best: float, zero: float, reason: str = "") -> Shift:
        return Shift(dx, dy, best, zero, n_edges, median, not reason, reason)

    need = max(MIN_EDGE_PX, round(MIN_EDGE_FRACTION * depth_mm.size))
    if n_edges < need:
        return result(0, 0, math.nan, math.nan, f"{n_edges} depth-edge pixels (fewer than {need})")
    if chance <= 0:
        return result(0, 0, math.nan, math.nan, "no colour edges where there is depth")
    levels = max(0, math.ceil(math.log2(max(max_shift_px, 1) / COARSE_RADIUS_PX)))
    best = np.zeros(2, np.int64)
    for level in range(levels, -1, -1):
        f = 2**level
        if f > 1:
            size = (max(1, c.shape[1] // f), max(1, c.shape[0] // f))
            c_l = cv2.resize(c, size, interpolation=cv2.INTER_AREA)
            e_l = cv2.resize(edges.astype(np.float32), size, interpolation=cv2.INTER_AREA)
            n_l = cv2.resize(normal, size, interpolation=cv2.INTER_AREA)
        else:
            c_l, e_l, n_l = c, edges.astype(np.float32), normal
        # The coarse levels search many shifts to within a few pixels: fewer points are enough there.
        pts, weights, reach = _points(e_l, n_l, GAP_PX / f, MAX_POINTS // f)
        if level == levels:
            shifts = _grid(0, 0, math.ceil(max_shift_px / f))
        else:
            shifts = _grid(int(best[0]) * 2, int(best[1]) * 2, 2)
        shifts = shifts[(np.abs(shifts) * f <= max_shift_px).all(axis=1)]
        scores = _scores(c_l, pts, weights, reach, shifts)
        # Edges beside holes fit over a range of shifts: of those fitting (nearly) best, the smallest.
        near_best = np.flatnonzero(scores >= scores.max() * (1.0 - TIE))
        best = shifts[near_best[np.argmin(np.hypot(shifts[near_best, 0], shifts[near_best, 1]))]]
    pts, weights, reach = _points(edges.astype(np.float32), normal, GAP_PX)
    top, zero = _scores(c, pts, weights, reach, np.array([best, [0, 0]]))
    dx, dy = int(best[0]), int(best[1])
    lift, lift0 = top / chance, zero / chance
    if max(abs(dx), abs(dy)) >= max_shift_px:
        return result(dx, dy, lift, lift0, f"best at the search limit ({max_shift_px} px): no clear fit")
    if lift < MIN_LIFT:
        return result(dx, dy, lift, lift0, f"depth and colour edges agree nowhere (best {lift:.2f}x chance)")
    return result(dx, dy, lift, lift0)


def warn_threshold_px(frame: Frame) -> float:
    """The shift above which depth is off: 3 px, or one depth pixel as it lands in colour if larger."""
    if frame.depth_intrinsics is None:
        return MIN_WARN_PX
    return max(MIN_WARN_PX, frame.intrinsics.fx / frame.depth_intrinsics.fx)


# ------------------------------------------------------------------ extrinsic variants


def variants(ext: Extrinsics) -> list[tuple[str, Extrinsics, bool]]:
    """(name, extrinsic, images mirrored) to try; a variant equal to an earlier one is left out (with an
    identity rotation the inverse is the negated translation)."""
    r, t = ext.rotation, ext.translation
    found: list[tuple[str, Extrinsics, bool]] = []
    for name, cand, mirrored in (
        ("as given", ext, False),
        ("negated translation", Extrinsics(r, -t), False),
        ("inverse", Extrinsics(r.T, -r.T @ t), False),
        ("mirrored", ext, True),
    ):
        same = (m == mirrored and np.allclose(e.rotation, cand.rotation)
                and np.allclose(e.translation, cand.translation) for _, e, m in found)
        if not any(same):
            found.append((name, cand, mirrored))
    return found


def _halved(intr: CameraIntrinsics, decimate: bool) -> CameraIntrinsics:
    """The camera of the image taken every other pixel (decimate) or averaged over 2x2 (INTER_AREA)."""
    off = 0.0 if decimate else 0.5
    return CameraIntrinsics(intr.width // 2, intr.height // 2, intr.fx / 2, intr.fy / 2,
                            (intr.cx - off) / 2, (intr.cy - off) / 2, intr.coeffs)


def score_variants(frame: Frame, raw_depth: np.ndarray) -> dict[str, Shift]:
    """Each variant's shift and agreement, from the raw depth (in the depth camera) re-registered with it.

    Both images are halved first: re-registering is the costly part, and a wrong variant is off by tens
    of pixels, not one.
    """
    assert frame.depth_intrinsics is not None and frame.depth_to_color is not None
    d_intr, c_intr = _halved(frame.depth_intrinsics, True), _halved(frame.intrinsics, False)
    depth = np.ascontiguousarray(raw_depth[: d_intr.height * 2 : 2, : d_intr.width * 2 : 2])
    color = cv2.resize(frame.color, (c_intr.width, c_intr.height), interpolation=cv2.INTER_AREA)
    out: dict[str, Shift] = {}
    for name, ext, mirrored in variants(frame.depth_to_color):
        d, c = (depth[:, ::-1].copy(), color[:, ::-1].copy()) if mirrored else (depth, color)
        registered = register_depth(d, d_intr, c_intr, ext, frame.depth_scale).astype(np.float32)
        shift = estimate_shift(c, registered * np.float32(frame.depth_mm_per_unit), MAX_SHIFT_PX // 2)
        out[name] = replace(shift, dx_px=shift.dx_px * 2, dy_px=shift.dy_px * 2)  # in full-size colour pixels
    return out


def better_variant(scored: dict[str, Shift]) -> list[str]:
    """The variants fitting clearly better than the given one, simplest first ([] when none does)."""
    given = scored.get("as given")
    ok = {n: s for n, s in scored.items() if s.measurable}
    if given is None or not ok:
        return []
    base = given.agreement_at_zero if given.measurable else 1.0
    top = max(s.agreement_at_zero for s in ok.values())
    # ties (a mirrored image and a negated translation look alike when the principal points are central)
    return [n for n, s in ok.items() if n != "as given"
            and s.agreement_at_zero > base * BETTER_MARGIN and s.agreement_at_zero * BETTER_MARGIN >= top]


# ------------------------------------------------------------------ the survey's check


class RegistrationCheck:
    """Checks the first frames and then every `every`-th as a survey reads them; the extrinsic variants
    once, on the first measurable frame, where `raw_depth(index)` gives the depth before registration."""

    def __init__(
        self,
        raw_depth: Callable[[int], np.ndarray | None] | None = None,
        on_warning: Callable[[str], None] | None = None,
        first: int = CHECK_FIRST,
        every: int = CHECK_EVERY,
        stats: Any = None,
    ) -> None:
        self.raw_depth = raw_depth
        self.on_warning = on_warning
        self.stats = stats  # a SurveyStats: its `registration` is kept up to date, so a failed survey has it too
        self.first, self.every = first, max(1, every)
        self.shifts: list[Shift] = []
        self.variants: dict[str, Shift] | None = None
        self.threshold_px = MIN_WARN_PX
        self.intrinsics: CameraIntrinsics | None = None
        self.checked = 0
        self.ms = 0.0  # spent checking, in all
        self.warned: str | None = None

    def watch(self, frames: Iterable[Frame]) -> Iterator[Frame]:
        for n, frame in enumerate(frames):
            if n < self.first or n % self.every == 0:
                self.observe(frame)
                if n == self.first - 1:
                    self.finish()
            yield frame

    def observe(self, frame: Frame) -> None:
        if not frame.depth.any():
            return
        t0 = time.perf_counter()
        self.checked += 1
        self.intrinsics = frame.intrinsics
        self.threshold_px = warn_threshold_px(frame)
        shift = estimate_shift(frame.color, frame.depth_mm())
        self.shifts.append(shift)
        if (self.variants is None and shift.measurable
                and self.raw_depth is not None and frame.depth_to_color is not None):
            raw = self.raw_depth(frame.index)
            if raw is not None:
                self.variants = score_variants(frame, raw)
        self.ms += (time.perf_counter() - t0) * 1e3
        if self.stats is not None:
            self.stats.registration = self.summary()

    def _measured(self) -> list[Shift]:
        return [s for s in self.shifts if s.measurable]

    def summary(self) -> dict[str, Any] | None:
        """For the survey summary and the manifest; None when no frame with depth was checked."""
        if not self.checked:
            return None
        ok = self._measured()
        out: dict[str, Any] = {"frames_checked": self.checked, "frames_measurable": len(ok),
                               "warn_above_px": round(self.threshold_px, 2), "check_ms": round(self.ms, 1)}
        if not ok:
            out.update(measurable=False, reason=self.shifts[-1].reason)
            return out
        dx, dy = float(np.median([s.dx_px for s in ok])), float(np.median([s.dy_px for s in ok]))
        z = float(np.median([s.median_depth_mm for s in ok]))
        assert self.intrinsics is not None
        out.update(
            measurable=True,
            shift_px=[dx, dy],
            shift_mm=[round(dx * z / self.intrinsics.fx, 1), round(dy * z / self.intrinsics.fy, 1)],
            at_depth_mm=round(z, 0),
            agreement=round(float(np.median([s.agreement for s in ok])), 2),
            agreement_as_registered=round(float(np.median([s.agreement_at_zero for s in ok])), 2),
            off=math.hypot(dx, dy) > self.threshold_px,
        )
        if self.variants is not None:
            out["variants"] = {
                n: {"shift_px": [s.dx_px, s.dy_px], "agreement_as_registered": round(float(s.agreement_at_zero), 2)}
                if s.measurable else {"measurable": False, "reason": s.reason}
                for n, s in self.variants.items()
            }
            out["better_variant"] = better_variant(self.variants) or None
        return out

    def finish(self) -> str | None:
        """Warn (once) when depth is off the colour edges; the warning's text, or None."""
        summary = self.summary()
        if self.warned is not None or not summary or not summary.get("measurable"):
            return None
        if not summary["off"]:
            return None
        better = summary.get("better_variant")
        (dx, dy), (mx, my) = summary["shift_px"], summary["shift_mm"]
        text = (f"registered depth lies {math.hypot(dx, dy):.0f} px off the colour edges (colour = depth + "
                f"({dx:+.0f}, {dy:+.0f}) px, ({mx:+.0f}, {my:+.0f}) mm at {summary['at_depth_mm'] / 1000:.2f} m; "
                f"over {self.threshold_px:.1f} px: depth at the edges of fruit may be the surface behind)")
        if better:
            text += (f"; depth_to_color fits better as the {' or '.join(better)}"
                     " (p_color = R p_depth + t; see docs/folder-input.md)")
        self.warned = text
        if self.on_warning is not None:
            self.on_warning(text)
        return text


def describe(summary: dict[str, Any]) -> str:
    """One line of a `RegistrationCheck.summary()` for the survey summary."""
    if not summary.get("measurable"):
        return f"not measurable ({summary.get('reason', '')})"
    (dx, dy), (mx, my) = summary["shift_px"], summary["shift_mm"]
    text = (f"shift ({dx:+.0f}, {dy:+.0f}) px = ({mx:+.0f}, {my:+.0f}) mm at {summary['at_depth_mm'] / 1000:.2f} m, "
            f"agreement {summary['agreement_as_registered']:.2f} as registered, {summary['agreement']:.2f} shifted"
            + (" (OFF)" if summary["off"] else ""))
    if summary.get("better_variant"):
        text += f"; fits better: {' or '.join(summary['better_variant'])}"
    return text
