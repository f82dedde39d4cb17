"""The result of a calibration check: named metrics, each with its pass / warn / fail, and the overall.

A check builds a `CheckReport`, adds metrics with the thresholds that judge them, and the CLI prints
it as a table, writes it as JSON (`--report PATH`) and logs it to a recording.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

from fieldsize.errors import SinkError

Status = Literal["pass", "warn", "fail", "info"]
_ORDER = {"info": 0, "pass": 1, "warn": 2, "fail": 3}


@dataclass
class Metric:
    name: str  # the report key, e.g. "plane_rms_mm"
    value: float | str | None
    unit: str = ""
    status: Status = "info"
    limit: str = ""  # how it was judged, e.g. "<= 2% of distance"
    note: str = ""


def judge(value: float, warn_above: float, fail_above: float) -> Status:
    """pass below `warn_above`, warn up to `fail_above`, fail beyond (and for NaN)."""
    if value is None or not math.isfinite(value):
        return "fail"
    if value > fail_above:
        return "fail"
    return "warn" if value > warn_above else "pass"


@dataclass
class CheckReport:
    check: str  # "depth-quality", "intrinsics", ...
    input: str
    metrics: list[Metric] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)  # fitted values a user or a profile reuses
    created: str = field(default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds"))

    def add(self, name: str, value: Any, unit: str = "", status: Status = "info", limit: str = "",
            note: str = "") -> Metric:
        metric = Metric(name, value, unit, status, limit, note)
        self.metrics.append(metric)
        return metric

    @property
    def status(self) -> Status:
        worst = max((_ORDER[m.status] for m in self.metrics), default=0)
        return "pass" if worst <= 1 else ("warn" if worst == 2 else "fail")

    def value(self, name: str) -> Any:
        for m in self.metrics:
            if m.name == name:
                return m.value
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"check": self.check, "input": self.input, "created": self.created,
                               "status": self.status}
        for m in self.metrics:
            out[m.name] = _plain(m.value)
        out["metrics"] = [
            {"name": m.name, "value": _plain(m.value), "unit": m.unit, "status": m.status, "limit": m.limit,
             "note": m.note}
            for m in self.metrics
        ]
        out["details"] = _plain(self.details)
        return out

    def write(self, path: Path) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")
        except OSError as exc:
            raise SinkError(f"cannot write report {path}: {exc.strerror or exc}") from None


def _plain(value: Any) -> Any:
    """JSON-safe: numpy scalars and arrays unpacked, NaN and inf as null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value
