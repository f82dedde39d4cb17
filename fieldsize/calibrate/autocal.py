"""The `on-chip` and `tare` checks: a live D4xx's own self-calibration, through pyrealsense2's
auto-calibration API, judged with Intel's health-check thresholds (|health| < 0.25 good, 0.25-0.75 could
be improved, > 0.75 recalibrate). The new calibration table is written to the camera only when asked.

`open_device` is the one place that touches the SDK; tests replace it with a fake device.
"""

from __future__ import annotations

import json
from typing import Any

from fieldsize.calibrate.report import CheckReport, judge
from fieldsize.errors import ConfigError, NoCameraError, SourceError

HEALTH_GOOD = 0.25
HEALTH_RECALIBRATE = 0.75
HEALTH_LIMIT = f"|.| < {HEALTH_GOOD} good, up to {HEALTH_RECALIBRATE} could improve, above: recalibrate"


def open_device(serial: str | None = None) -> Any:
    """The connected D4xx as an `rs.auto_calibrated_device`; NoCameraError when there is none."""
    from fieldsize.sources.realsense import _require_camera, _rs

    rs = _rs()
    _require_camera(rs, serial)
    for device in rs.context().query_devices():
        if serial is None or device.get_info(rs.camera_info.serial_number) == serial:
            if not device.is_auto_calibrated_device():
                name = device.get_info(rs.camera_info.name)
                raise SourceError(f"{name} does not support on-chip calibration (a D400-series camera does)")
            return rs.auto_calibrated_device(device)
    raise NoCameraError("no RealSense camera connected (check the USB 3 cable, or use a recording instead)")


def _run(check: str, device: Any, table: list[int], health: tuple[float, float], apply: bool,
         extra: dict[str, Any]) -> CheckReport:
    report = CheckReport(check, "live")
    for name, value in extra.items():
        report.add(name, value)
    report.add("health", float(health[0]), "", judge(abs(float(health[0])), HEALTH_GOOD, HEALTH_RECALIBRATE),
               HEALTH_LIMIT)
    report.add("health_2", float(health[1]), note="the SDK's second health number, not judged")
    if apply:
        device.set_calibration_table(table)
        device.write_calibration()
    report.add("applied", "yes" if apply else "no",
               note="new table written to the camera" if apply else "pass --apply to write the new table")
    report.details = {"calibration_table_bytes": len(table)}
    return report


def run_on_chip(device: Any, speed: int = 3, timeout_ms: int = 20000, apply: bool = False) -> CheckReport:
    """On-chip calibration (depth noise) at `speed` 0 (very fast) .. 4 (white wall); the health says how far
    the camera's current calibration was from the one found."""
    settings = {"calib type": 0, "speed": speed, "scan parameter": 0, "data sampling": 0}
    try:
        table, health = device.run_on_chip_calibration(json.dumps(settings), timeout_ms)
    except RuntimeError as exc:
        raise SourceError(f"on-chip calibration failed: {exc} (the depth stream must not be in use elsewhere)") from None
    return _run("on-chip", device, list(table), health, apply, {"speed": speed})


def run_tare(device: Any, ground_truth_mm: float, accuracy: int = 2, timeout_ms: int = 20000,
             apply: bool = False) -> CheckReport:
    """Tare calibration (absolute distance) against a flat target `ground_truth_mm` away."""
    if not ground_truth_mm > 0:
        raise ConfigError(f"--ground-truth-mm: must be positive, got {ground_truth_mm}")
    settings = {"average step count": 20, "step count": 20, "accuracy": accuracy, "scan parameter": 0,
                "data sampling": 0}
    try:
        table, health = device.run_tare_calibration(float(ground_truth_mm), json.dumps(settings), timeout_ms)
    except RuntimeError as exc:
        raise SourceError(f"tare calibration failed: {exc} (aim at a flat target filling the view)") from None
    return _run("tare", device, list(table), health, apply, {"ground_truth_mm": float(ground_truth_mm)})
