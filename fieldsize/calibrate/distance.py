"""`distance`: flat targets at known distances -> slope, bias, R2, bias-corrected RMSE and a depth correction.

The statistics follow seed 002 (section 3.1, Table 2): slope of the least-squares line of measured on true
distance, bias = mean(measured - true), RMSE-bc = the RMS of the errors after removing that bias. Each
frame is one sample: its robust plane's z on the ray through the ROI centre against the true z on that ray
(a known distance, or the frame's plane in a synth scene JSON). The correction z' = scale * z + offset is
the least-squares line of true on measured (offset only with a single distance).

Judging: |slope - 1| <= 0.5% pass, <= 1% warn (a depth scale error fails); |bias| <= 10 mm pass, <= 20 mm
warn; RMSE-bc <= 1% of the mean distance pass, <= 2% warn.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldsize.calibrate.calibration_file import DepthCorrection
from fieldsize.calibrate.plane import (
    CENTRE_ROI,
    MIN_PLANE_POINTS,
    Roi,
    check_known_distance,
    fit_robust,
    roi_points,
)
from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.errors import SourceError
from fieldsize.types import Frame


@dataclass(frozen=True)
class DistanceSample:
    frame: int
    measured_mm: float
    true_mm: float
    input: str


def parse_input(spec: str) -> tuple[str, float | None]:
    """'FILE.db3:1000' -> ('FILE.db3', 1000.0); 'FILE.db3' -> ('FILE.db3', None); an implausible distance
    ('FILE.db3:-500', ':0') is a ConfigError."""
    path, sep, tail = spec.rpartition(":")
    if sep and path:
        try:
            known = float(tail)
        except ValueError:
            pass
        else:
            return path, check_known_distance(known, f"{spec}")
    return spec, None


def scene_planes(recording: str | Path) -> dict[int, dict[str, object]] | None:
    """The per-frame true planes from the synth scene JSON beside a recording, or None when there is none."""
    scene = Path(recording).with_suffix(".scene.json")
    if not scene.is_file():
        return None
    try:
        doc = json.loads(scene.read_text(encoding="utf-8"))
        return {int(e["frame"]): e["plane"] for e in doc["per_frame"] if "plane" in e}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SourceError(f"{scene}: unreadable scene description ({exc})") from None


def measure_samples(frames: Iterable[Frame], input_name: str, known_mm: float | None,
                    planes: dict[int, dict[str, object]] | None, roi: Roi = CENTRE_ROI,
                    max_frames: int | None = None) -> list[DistanceSample]:
    """One sample per frame with enough depth; the truth is `known_mm` or the frame's plane in `planes`."""
    if known_mm is None and not planes:
        raise SourceError(f"no known distance for {input_name}: pass it as {input_name}:MM "
                          "or keep its .scene.json beside it")
    samples = []
    for count, frame in enumerate(frames, start=1):
        points, _, ray = roi_points(frame, roi)
        if len(points) >= MIN_PLANE_POINTS:
            if known_mm is not None:
                truth = known_mm
            else:
                plane = (planes or {}).get(frame.index)
                if plane is None:
                    continue
                normal = np.asarray(plane["normal"], dtype=np.float64)
                truth = float(plane["distance_mm"]) / float(normal @ ray)  # type: ignore[arg-type]
            samples.append(DistanceSample(frame.index, fit_robust(points)[0].z_along_ray(ray), truth, input_name))
        if max_frames is not None and count >= max_frames:
            break
    return samples


SCALE_LIMITS = (0.5, 2.0)  # DepthCorrection's: a depth camera off by more is not corrected, it is broken


def fit_correction(measured: np.ndarray, true: np.ndarray) -> DepthCorrection:
    """The least-squares z' = scale * z + offset; SourceError when no such correction can be trusted (a
    scale beyond SCALE_LIMITS, or none at all): the inputs are then not flat targets at the distances given."""
    if np.ptp(true) < 1.0:
        return DepthCorrection(scale=1.0, offset_mm=float(np.mean(true - measured)))
    with np.errstate(all="ignore"):
        scale, offset = np.polyfit(measured, true, 1) if np.ptp(measured) > 0 else (math.inf, math.nan)
    low, high = SCALE_LIMITS
    if not (math.isfinite(scale) and math.isfinite(offset) and low < scale < high):
        why = (f"its scale would be {scale:.3g}, outside {low:g}-{high:g}" if math.isfinite(scale)
               else "every distance measured the same")
        raise SourceError(
            f"no depth correction fits these inputs ({why}): they are not flat targets at the distances given "
            "(check each INPUT:MM and that the target fills the --roi)"
        )
    return DepthCorrection(scale=float(scale), offset_mm=float(offset))


def check_distance(samples: list[DistanceSample], input_name: str = "") -> CheckReport:
    if len(samples) < 2:
        raise SourceError(f"distance needs at least 2 frames with a measurable target, got {len(samples)}")
    measured = np.array([s.measured_mm for s in samples])
    true = np.array([s.true_mm for s in samples])
    ok = np.isfinite(measured)
    measured, true = measured[ok], true[ok]
    if len(measured) < 2:
        raise SourceError(f"distance needs at least 2 frames with a measurable target, got {len(measured)}")
    correction = fit_correction(measured, true)
    error = measured - true
    bias = float(error.mean())
    rmse_bc = float(np.sqrt(np.mean((error - bias) ** 2)))
    several = np.ptp(true) >= 1.0
    slope = float(np.polyfit(true, measured, 1)[0]) if several else math.nan
    r2 = float(np.corrcoef(true, measured)[0, 1] ** 2) if several else math.nan
    corrected = correction.scale * measured + correction.offset_mm
    report = CheckReport("distance", input_name)
    if several:
        report.add("slope", slope, "", judge(abs(slope - 1.0) * 100.0, 0.5, 1.0), "|slope-1| <= 0.5% pass, <= 1% warn")
    else:
        report.add("slope", None, note="one distance only: no slope")
    report.add("bias_mm", bias, "mm", judge(abs(bias), 10.0, 20.0), "|bias| <= 10 mm pass, <= 20 mm warn")
    report.add("r2", r2, "")
    mean_true = float(true.mean())
    report.add("rmse_bc_mm", rmse_bc, "mm", judge(100.0 * rmse_bc / mean_true, 1.0, 2.0),
               "<= 1% of distance pass, <= 2% warn", "bias-corrected RMSE (seed 002)")
    report.add("scale", correction.scale, "", note="correction z' = scale*z + offset")
    report.add("offset_mm", correction.offset_mm, "mm")
    report.add("corrected_rmse_mm", float(np.sqrt(np.mean((corrected - true) ** 2))), "mm",
               note="after the correction")
    per_distance = []
    for value in np.unique(np.round(true)):
        at = np.round(true) == value
        per_distance.append({"true_mm": float(true[at].mean()), "measured_mm": float(measured[at].mean()),
                             "error_mm": float(error[at].mean()), "frames": int(at.sum())})
    report.details.update(samples=int(ok.sum()), per_distance=per_distance,
                          depth_correction=correction.model_dump())
    return report
