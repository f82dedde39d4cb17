"""`depth-quality`: Intel's Depth Quality Tool metrics on a flat target filling a central region.

Per frame: fill rate (valid pixels in the ROI), a robust plane fit (least squares, then refitted on the
points within 3 robust sigmas), the plane RMS (mm, % of distance), the sub-pixel RMS (the plane residuals
as disparity, d = f*B/z so delta_d = residual * f * B / z^2, f the depth camera's fx), the Z accuracy
against the known distance (the plane's z on the ray through the ROI centre) and the target's tilt.
Frames are averaged; the per-frame spread is reported too.

Judging (documented choices):
- Z accuracy: the D435 spec is 2% or better at 2 m: |error| < 2% pass, < 4% warn, else fail.
- plane RMS against the theoretical stereo noise sigma = z^2 * subpixel / (f * B) (subpixel 0.08 px, the
  D435's typical figure) combined with the depth unit's rounding (unit/sqrt(12)): up to 1.5x pass,
  up to 2.5x warn, else fail.
- sub-pixel RMS: <= 0.1 px pass (Intel's "good"), <= 0.2 px warn, else fail.
- fill rate: >= 90% pass, >= 70% warn, else fail. Tilt is information (Z accuracy wants it near 0).
- one distance per input: frames whose measured target distances span more than
  max(4 x the theoretical RMS, 3% of the median distance) (a recording through several distances, e.g. the
  default `synth wall`) are refused with a SourceError rather than averaged; record one input per distance
  (`synth wall --distance-mm D`) or use `calibrate distance` for several.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from fieldsize.calibrate.plane import (
    CENTRE_ROI,
    MIN_PLANE_POINTS,
    Roi,
    fit_least_squares,
    check_known_distance,
    fit_robust,
    roi_points,
)
from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.calibrate.stereo import D435_BASELINE_MM
from fieldsize.errors import SourceError
from fieldsize.types import Frame

D435_SUBPIXEL_PX = 0.08
DISTANCE_SPREAD_SIGMAS = 4.0  # the per-frame distances may span this many theoretical RMS ...
DISTANCE_SPREAD_FRACTION = 0.03  # ... or this share of the median distance, whichever is larger


def depth_focal_px(frame: Frame) -> float:
    """The depth camera's fx (disparity is measured in its pixels); the colour fx when it is not known."""
    return (frame.depth_intrinsics or frame.intrinsics).fx


def theoretical_rms_mm(z_mm: float, focal_px: float, baseline_mm: float, unit_mm: float = 0.0,
                       subpixel_px: float = D435_SUBPIXEL_PX) -> float:
    """Stereo depth noise at z (z^2 * subpixel / (f * B)) combined with the rounding to whole depth units."""
    stereo = z_mm**2 * subpixel_px / (focal_px * baseline_mm)
    return math.sqrt(stereo**2 + unit_mm**2 / 12.0)


def frame_metrics(frame: Frame, roi: Roi = CENTRE_ROI, baseline_mm: float = D435_BASELINE_MM) -> dict[str, float]:
    """The per-frame metrics (fill_rate in %, lengths in mm, subpixel in px, tilt in degrees)."""
    points, fill, ray = roi_points(frame, roi)
    if len(points) < MIN_PLANE_POINTS:
        return {"fill_rate": 100.0 * fill, "plane_rms_mm": math.nan, "subpixel_rms_px": math.nan,
                "distance_mm": math.nan, "tilt_deg": math.nan, "outliers_pct": math.nan}
    plane, inliers = fit_robust(points, start=fit_least_squares(points))
    kept = points[inliers]
    residuals = plane.residuals(kept)
    disparity_error = residuals * depth_focal_px(frame) * baseline_mm / kept[:, 2] ** 2
    return {
        "fill_rate": 100.0 * fill,
        "plane_rms_mm": float(np.sqrt(np.mean(residuals**2))),
        "subpixel_rms_px": float(np.sqrt(np.mean(disparity_error**2))),
        "distance_mm": plane.z_along_ray(ray),
        "tilt_deg": plane.tilt_deg,
        "outliers_pct": 100.0 * (1.0 - float(inliers.mean())),
    }


def check_depth_quality(frames: Iterable[Frame], distance_mm: float | None, input_name: str = "",
                        roi: Roi = CENTRE_ROI, baseline_mm: float = D435_BASELINE_MM,
                        max_frames: int | None = None) -> CheckReport:
    """Average the per-frame metrics of a flat-target recording and judge them (module docstring)."""
    if distance_mm is not None:
        check_known_distance(distance_mm)
    per_frame: list[dict[str, float]] = []
    focal = unit = math.nan
    for frame in frames:
        per_frame.append(frame_metrics(frame, roi, baseline_mm))
        focal, unit = depth_focal_px(frame), frame.depth_mm_per_unit
        if max_frames is not None and len(per_frame) >= max_frames:
            break
    if not per_frame:
        raise SourceError(f"{input_name or 'input'} holds no frames")

    def mean(key: str) -> float:
        values = np.array([m[key] for m in per_frame])
        values = values[np.isfinite(values)]
        return float(values.mean()) if values.size else math.nan

    def spread(key: str) -> float:
        values = np.array([m[key] for m in per_frame])
        values = values[np.isfinite(values)]
        return float(values.std(ddof=1)) if values.size > 1 else 0.0

    _check_one_distance(per_frame, focal, baseline_mm, unit, input_name)
    report = CheckReport("depth-quality", input_name)
    fill = mean("fill_rate")
    report.add("fill_rate", fill, "%", judge(100.0 - fill, 10.0, 30.0), ">= 90% pass, >= 70% warn")
    distance = mean("distance_mm")
    rms = mean("plane_rms_mm")
    theory = theoretical_rms_mm(distance, focal, baseline_mm, unit) if math.isfinite(distance) else math.nan
    report.add("plane_rms_mm", rms, "mm", judge(rms / theory, 1.5, 2.5) if math.isfinite(theory) else "fail",
               "<= 1.5x theoretical pass, <= 2.5x warn", f"sd {spread('plane_rms_mm'):.3g} over frames")
    report.add("plane_rms_pct", 100.0 * rms / distance, "% of z")
    report.add("theoretical_rms_mm", theory, "mm", note=f"z^2*{D435_SUBPIXEL_PX}/(f*B), f={focal:.1f} px, "
               f"B={baseline_mm:g} mm, with {unit:g} mm rounding")
    subpixel = mean("subpixel_rms_px")
    report.add("subpixel_rms_px", subpixel, "px", judge(subpixel, 0.1, 0.2), "<= 0.1 pass, <= 0.2 warn",
               f"sd {spread('subpixel_rms_px'):.3g} over frames")
    report.add("distance_mm", distance, "mm", note=f"sd {spread('distance_mm'):.3g} over frames")
    if distance_mm is not None:
        accuracy = 100.0 * (distance - distance_mm) / distance_mm
        report.add("z_accuracy_pct", accuracy, "%", judge(abs(accuracy), 2.0, 4.0),
                   "|error| < 2% pass (D435 spec), < 4% warn", f"against {distance_mm:g} mm")
    else:
        report.add("z_accuracy_pct", None, "%", note="no --distance-mm given")
    report.add("tilt_deg", mean("tilt_deg"), "deg", note="plane normal vs optical axis")
    report.add("outliers_pct", mean("outliers_pct"), "%", note="ROI points outside 3 robust sigmas")
    report.details.update(frames=len(per_frame), roi=list(roi), baseline_mm=baseline_mm, depth_fx_px=focal,
                          per_frame=per_frame)
    return report


def _check_one_distance(per_frame: list[dict[str, float]], focal: float, baseline_mm: float, unit: float,
                        input_name: str) -> None:
    """Refuse frames that saw the target at several distances: their average would be no distance at all."""
    distances = np.array([m["distance_mm"] for m in per_frame])
    distances = distances[np.isfinite(distances)]
    if distances.size < 2:
        return
    low, high, median = float(distances.min()), float(distances.max()), float(np.median(distances))
    limit = max(DISTANCE_SPREAD_SIGMAS * theoretical_rms_mm(median, focal, baseline_mm, unit),
                DISTANCE_SPREAD_FRACTION * median)
    if high - low > limit:
        raise SourceError(
            f"{input_name or 'input'}: the target distance varies over the frames ({low:.0f}-{high:.0f} mm, more "
            f"than the {limit:.0f} mm the depth noise allows): depth-quality needs one distance per input; record "
            "one per distance (e.g. `fieldsize synth wall --distance-mm 1000`), pick frames with --max-frames, or "
            "use `calibrate distance` for several distances")
