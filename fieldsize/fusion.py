"""One record per fruit from a track's sightings: a weighted robust mean and its 95% interval.

Weights: a sighting counts by its depth fill (`depth_valid_fraction`) over the relative variance of its
depth noise (stereo: sigma_z = z^2 * subpixel / (f * B), so a size's sigma is size * sigma_z / z).
Sightings cut by the image edge, failing the shape test, seen only in part (an outline too hidden to
complete, a colour patch of a larger surface) or without usable depth do not size a fruit; occluded ones
count `occluded_weight` as much. The mean is a Huber M-estimate (robust to the odd bad sighting). Its 95%
interval combines, in quadrature, the t-interval of the weighted mean (spread between sightings, their
effective number shrunk for the correlation of consecutive frames), the depth-noise model's sigma of
that mean, and a floor for the error no number of sightings removes (`systematic_fraction` of the size).
A fruit with fewer than `min_sightings` usable sightings, or seen only in part in most of the sightings
that could size it, is counted but not sized.

Positions: `center_mm` is in the colour camera frame of each sighting (with a moving camera, where the
fruit was at about the middle of its sightings); `row_center_mm` is in the survey's row frame, the
camera's motion estimated from all tracked fruit (fieldsize.camera_motion), so fruit of one survey can
be mapped, and told apart, along the row.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import stdtrit

from fieldsize.camera_motion import CameraPath
from fieldsize.fruit_table import Fruit
from fieldsize.fusion_options import FusionOptions
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag

NOT_FOR_SIZE = (
    Flag.EDGE_CUT | Flag.SHAPE_REJECTED | Flag.NO_DEPTH | Flag.OUT_OF_RANGE | Flag.SIZE_FALLBACK | Flag.PARTIAL
    | Flag.NOT_FRUIT
)


def unverifiable(track: Track) -> bool:
    """True for a track that nothing showed to be a fruit. Either the depth check could never judge it and
    it was never measured: every sighting is `depth_unchecked`, and none had the depth to be located and
    sized as a whole fruit (no depth, depth on too little of it (`low_depth_fill`), a shape the sampler
    rejected, a part cut by the image edge...). It is a colour blob and nothing more (one in the stereo
    shadow of a nearer fruit, a patch of a plate seen through leaves, dead leaves far off with depth here
    and there); counting it would be a guess, so it is counted apart. A fruit against the sky, unchecked
    but sized from its own surface, is kept. Or it is a track of weak evidence only (flagged weak_evidence:
    a pale colour, or found by depth alone) that was never sized in a fruit's shape."""
    unchecked = int(Flag.DEPTH_UNCHECKED)
    if all(s.flags & unchecked and not (_measured(s) and not s.flags & int(Flag.LOW_DEPTH_FILL))
           for s in track.sightings):
        return True
    # Weak evidence (a pale colour, or depth alone) is a fruit only where the depth shows one: a track whose
    # every sighting the sampler rejected as no fruit's shape, or could not size at all (a piece of a leaf
    # standing out), was never shown to be one.
    weak = int(Flag.WEAK_EVIDENCE)
    return all(s.flags & weak and not _fruit_shaped(s) for s in track.sightings)


def _fruit_shaped(s: Sighting) -> bool:
    """Sized, in a shape the sampler took for a fruit's (perhaps in part)."""
    return not s.flags & int(Flag.SHAPE_REJECTED | Flag.NOT_FRUIT) and math.isfinite(s.height_mm) and math.isfinite(
        s.width_mm)


def _measured(s: Sighting) -> bool:
    return not s.flags & int(NOT_FOR_SIZE) and math.isfinite(s.height_mm) and math.isfinite(s.width_mm)


def is_fruit(track: Track) -> bool:
    """False for a track the depth check rejected: at least half of the sightings it could judge were not
    fruit (a background blob may pass now and then in the noise; a real fruit fails now and then when
    leaves hide its outline, but not most of the time); False too for a reference object (a tennis ball
    of known size the `reference` sampler ranged by) in half or more of its sightings."""
    flags = np.array([s.flags for s in track.sightings], dtype=np.int64)
    if np.mean((flags & int(Flag.REFERENCE)) != 0) >= 0.5:
        return False
    judged = (flags & int(Flag.DEPTH_UNCHECKED)) == 0
    if not judged.any():
        return True
    return bool(np.mean((flags[judged] & int(Flag.NOT_FRUIT)) != 0) < 0.5)
HUBER_K = 1.345
MAX_RHO = 0.8  # beyond this the lag-1 estimate from one short track says more about its drift than its noise


def huber_mean(values: np.ndarray, weights: np.ndarray, iterations: int = 20) -> float:
    """Weighted Huber M-estimate of location, the scale from the weighted MAD; NaN without weight."""
    values, weights = np.asarray(values, float), np.asarray(weights, float)
    keep = np.isfinite(values) & (weights > 0)
    values, weights = values[keep], weights[keep]
    if not values.size:
        return math.nan
    mu = weighted_median(values, weights)
    scale = 1.4826 * weighted_median(np.abs(values - mu), weights)
    if scale <= 1e-9:
        return float(np.average(values, weights=weights)) if np.ptp(values) == 0 else mu
    for _ in range(iterations):
        r = np.abs(values - mu) / scale
        w = weights * np.minimum(1.0, HUBER_K / np.maximum(r, 1e-12))
        new = float(np.sum(w * values) / np.sum(w))
        if abs(new - mu) < 1e-6 * scale:
            return new
        mu = new
    return mu


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, cumulative[-1] / 2)])


def lag1_autocorrelation(residuals: np.ndarray) -> float:
    """Correlation of each residual with the next (sightings in frame order), clipped to [0, MAX_RHO]."""
    r = np.asarray(residuals, float)
    if r.size < 3 or not np.any(r):
        return 0.0
    return float(np.clip(np.sum(r[:-1] * r[1:]) / np.sum(r * r), 0.0, MAX_RHO))


def t_interval(values: np.ndarray, weights: np.ndarray, mean: float) -> float:
    """Half-width of the 95% t-interval of a weighted mean of sightings in frame order.

    Residuals are clipped at HUBER_K robust SDs (weighted MAD), as the Huber mean clips them, so the
    odd wrong sighting the mean ignored does not blow up its interval. Effective sample size:
    (sum w)^2 / sum w^2, shrunk by (1 - rho) / (1 + rho) for the lag-1 autocorrelation rho of the
    residuals: consecutive frames see a fruit from almost the same place, so their errors are alike and
    forty sightings are not forty independent measurements.
    """
    w = weights / weights.sum()
    r = values - mean
    scale = 1.4826 * weighted_median(np.abs(r), w)
    if scale > 1e-9:
        r = np.clip(r, -HUBER_K * scale, HUBER_K * scale)
    n = 1.0 / np.sum(w**2)
    if n < 2.0 - 1e-9:
        return math.nan
    variance = np.sum(w * r**2) * n / (n - 1)
    rho = lag1_autocorrelation(r)
    independent = max(1.0, n * (1 - rho) / (1 + rho))
    # a t quantile below 2 degrees of freedom (12.7 at one) would make one bimodal track's interval useless
    return float(t_quantile_975(max(independent - 1, 2.0)) * math.sqrt(variance / independent))


def t_quantile_975(df: float) -> float:
    """The 97.5% quantile of Student's t with `df` degrees of freedom: scipy.stats.t.ppf(0.975, df), bit for
    bit (it calls this), at a fiftieth of its cost and without importing scipy.stats."""
    return stdtrit(df, 0.975)


def relative_depth_sigma(
    z_mm: np.ndarray, focal_px: np.ndarray, options: FusionOptions, own: np.ndarray | None = None
) -> np.ndarray:
    """sigma_z / z of a stereo camera at depth z (sigma_z = z^2 * subpixel / (f * B)); where `own` (the
    sampler's relative depth sigma, e.g. of a reference-ranged photo) is finite, that instead."""
    stereo = np.asarray(z_mm) * options.subpixel / (np.asarray(focal_px) * options.baseline_mm)
    if own is None:
        return stereo
    own = np.asarray(own, dtype=np.float64)
    return np.where(np.isfinite(own) & (own > 0), own, stereo)


def quality_weights(sightings: list[Sighting], options: FusionOptions) -> np.ndarray:
    """Each sighting's weight for sizing (0: not used)."""
    flags = np.array([s.flags for s in sightings], dtype=np.int64)
    fill = np.clip([s.depth_valid_fraction for s in sightings], 0.05, 1.0)
    z = np.array([s.center_mm[2] for s in sightings])
    rel = relative_depth_sigma(z, np.array([s.focal_px for s in sightings]), options,
                               np.array([s.depth_rel_sigma for s in sightings], float))
    sizes = np.array([[s.height_mm, s.width_mm] for s in sightings])
    usable = ((flags & int(NOT_FOR_SIZE)) == 0) & np.isfinite(sizes).all(axis=1) & np.isfinite(rel) & (rel > 0)
    weights = np.where(usable, fill / np.where(usable, rel, 1.0) ** 2, 0.0)
    # An occluded view counts by how much of its outline it saw, where the sampler measured that: of a
    # fruit going behind a leaf, the views that saw most of it size it.
    visible = np.array([s.outline_visible for s in sightings], float)
    occluded_factor = np.where(np.isfinite(visible), options.occluded_weight * np.clip(visible, 0, 1) ** 2,
                               options.occluded_weight)
    weights = np.where(flags & int(Flag.OCCLUDED), weights * occluded_factor, weights)
    return weights / weights.max() if weights.max() > 0 else weights


@dataclass(frozen=True)
class _CameraFused:
    """A track fused in the camera frame: its fruit without a row-frame position (NaN), and what places it."""

    fruit: Fruit
    frames: np.ndarray
    centers: np.ndarray
    position_weights: np.ndarray

    def placed(self, path: CameraPath | None) -> Fruit:
        """The fruit positioned in the row frame of `path` (the only part of fusing that depends on it)."""
        in_row = (path or CameraPath.still()).to_row(self.frames, self.centers)
        row_center = tuple(huber_mean(in_row[:, k], self.position_weights) for k in range(3))
        return replace(self.fruit, row_center_mm=row_center)  # type: ignore[arg-type]


def fuse(track: Track, options: FusionOptions, path: CameraPath | None = None) -> Fruit:
    return _fuse_in_camera(track, options).placed(path)


def _fuse_in_camera(track: Track, options: FusionOptions) -> _CameraFused:
    s = track.sightings
    weights = quality_weights(s, options)
    flags = np.array([x.flags for x in s], dtype=np.int64)
    centers = np.array([x.center_mm for x in s])
    used = weights > 0
    # When most of the views that could size the fruit see only part of it, the rest most likely do too.
    # A view of a fruit's track that the depth check rejected saw a patch of its surface: a partial view too.
    in_part = int(Flag.PARTIAL | Flag.NOT_FRUIT)
    could_size = (flags & int(NOT_FOR_SIZE & ~in_part)) == 0
    partial = could_size.any() and np.mean((flags[could_size] & in_part) != 0) >= 0.5
    sized = int(used.sum()) >= options.min_sightings and not partial
    position_weights = weights if used.any() else np.isfinite(centers).all(axis=1).astype(float)
    center = tuple(huber_mean(centers[:, k], position_weights) for k in range(3))
    world_center = None
    if all(x.world_mm is not None for x in s):
        in_world = np.array([x.world_mm for x in s], float)
        world_center = tuple(huber_mean(in_world[:, k], position_weights) for k in range(3))
    sizes = {}
    for name in ("height_mm", "width_mm"):
        values = np.array([getattr(x, name) for x in s])
        if not sized:
            sizes[name] = (math.nan, math.nan)
            continue
        v, w = values[used], weights[used]
        mean = huber_mean(v, w)
        rel = relative_depth_sigma(centers[used, 2], np.array([x.focal_px for x in s])[used], options,
                                   np.array([x.depth_rel_sigma for x in s], float)[used])
        model_sigma = math.sqrt(np.sum((w * v * rel) ** 2)) / w.sum()
        spread = t_interval(v, w, mean)
        floor = options.systematic_fraction * mean
        sizes[name] = (mean, math.sqrt((0.0 if math.isnan(spread) else spread) ** 2 + (1.96 * model_sigma) ** 2
                                       + floor**2))
    mass = np.array([x.mass_g for x in s])
    fruit_flags = []
    if np.mean((flags & int(Flag.OCCLUDED)) != 0) > 0.5:
        fruit_flags.append("occluded")
    if np.all((flags & int(Flag.EDGE_CUT)) != 0):
        fruit_flags.append("edge_cut")
    if partial:
        fruit_flags.append("partial")
    elif not sized and np.all((flags & int(Flag.NO_REFERENCE)) != 0):
        fruit_flags.append("no_reference")  # an RGB-only photo without a reference object to range it by
    elif not sized:
        fruit_flags.append("few_sightings")
    votes = Counter(x.class_name for x in s)
    fruit = Fruit(
        fruit_id=track.track_id,
        class_name=max(votes, key=lambda name: (votes[name], name)),
        sightings=len(s),
        sized=sized,
        first_frame=track.first_frame,
        last_frame=track.last_frame,
        center_mm=center,  # type: ignore[arg-type]
        height_mm=sizes["height_mm"][0],
        width_mm=sizes["width_mm"][0],
        height_ci95_mm=sizes["height_mm"][1],
        width_ci95_mm=sizes["width_mm"][1],
        mass_g=huber_mean(mass[used], weights[used]) if sized else math.nan,
        flags=tuple(fruit_flags),
        track_ids=(track.track_id, *track.merged_ids),
        world_center_mm=world_center,  # type: ignore[arg-type]
    )
    return _CameraFused(fruit, np.array([x.frame for x in s]), centers, position_weights)


def fuse_all(tracks: list[Track], options: FusionOptions, path: CameraPath) -> list[Fruit]:
    """Every track fused, positioned in the row frame of `path` (the fruit stage's one camera path)."""
    return [fuse(t, options, path) for t in tracks]


class FusionCache:
    """`fuse_all` for the fruit stage, which fuses every track again at every table: a track whose sightings
    are the very objects they were at the last table (same id, same joined fragments, same options) keeps
    what fusing it gave then, and only its row-frame position, which depends on the table's camera path, is
    computed again. The same numbers as fusing afresh (tests/test_fusion_cache.py)."""

    def __init__(self) -> None:
        self._fused: dict[int, tuple[tuple[Sighting, ...], tuple[int, ...], FusionOptions, _CameraFused]] = {}

    def fuse_all(self, tracks: list[Track], options: FusionOptions, path: CameraPath) -> list[Fruit]:
        kept: dict[int, tuple[tuple[Sighting, ...], tuple[int, ...], FusionOptions, _CameraFused]] = {}
        fruits = []
        for track in tracks:
            entry = self._fused.get(track.track_id)
            if entry is None or not _unchanged(entry[0], track.sightings) or entry[1] != track.merged_ids \
                    or entry[2] is not options:
                entry = (tuple(track.sightings), track.merged_ids, options, _fuse_in_camera(track, options))
            kept[track.track_id] = entry
            fruits.append(entry[3].placed(path))
        self._fused = kept  # tracks gone from this table (joined into another) are forgotten
        return fruits


def _unchanged(before: tuple[Sighting, ...], now: list[Sighting]) -> bool:
    # identity, not equality: the cache holds the sightings it fused, so no id can be reused meanwhile
    return len(before) == len(now) and all(a is b for a, b in zip(before, now))
