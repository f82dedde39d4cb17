"""Writing an export: FILE.csv (one row per fruit class x size class), FILE.json (everything) and a PNG
histogram (bars: expected counts, error bars: their SD, dots: hard counts, diamonds: a reference sample)."""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from fieldsize.errors import ConfigError, SinkError
from fieldsize.export.report import ALL, Report
from fieldsize.export.stats import PERCENTILES

CSV_COLUMNS = (
    "class_name", "size_class", "axis", "unit", "lower", "upper", "count", "share", "expected_count",
    "expected_count_sd", "reference_count", "mean", "sd", "ci95_low", "ci95_high", *(f"p{p}" for p in PERCENTILES), "sample_size",
    "total_mass_g", "not_sized",
)
SUFFIXES = (".csv", ".json")
PANEL_INCHES = (6.0, 4.5)
DPI = 100


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else ""
    return str(value)


def write_csv(report: Report, path: Path) -> None:
    lines = [list(CSV_COLUMNS)]
    for row in report.total.rows:
        d = row.to_dict()
        d.update(axis=report.scheme.axis, unit=report.scheme.unit)
        d["not_sized"] = report.total.not_sized[row.class_name] if row.size_class == ALL else None
        lines.append([_cell(d.get(c)) for c in CSV_COLUMNS])
    with open(path, "w", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerows(lines)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_json(report: Report, path: Path) -> None:
    path.write_text(json.dumps(_json_safe(report.to_dict()), indent=2) + "\n", encoding="utf-8")


def write_png(report: Report, path: Path) -> None:
    os.environ.setdefault("MPLCONFIGDIR", str(Path(tempfile.gettempdir()) / "fieldsize-matplotlib"))
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    class_names = list(report.total.counted)
    fig = Figure(figsize=(PANEL_INCHES[0] * len(class_names), PANEL_INCHES[1]), dpi=DPI)
    axes = fig.subplots(1, len(class_names), squeeze=False)[0]
    labels = [c.name for c in report.scheme.classes]
    for ax, class_name in zip(axes, class_names):
        rows = [r for r in report.total.rows if r.class_name == class_name and r.size_class != ALL]
        x = list(range(len(rows)))
        ax.bar(x, [r.expected for r in rows], yerr=[r.expected_sd for r in rows], capsize=4, color="#d9534f",
               alpha=0.8, label="expected count \u00b1 SD")
        ax.plot(x, [r.count for r in rows], "ko", label="measured count")
        if report.reference is not None:
            ax.plot(x, [r.reference_count for r in rows], "D", color="#1f5fa8", mfc="none", markersize=9, mew=1.8,
                    label=f"reference ({Path(report.reference).name})")
        ax.set_xticks(x, labels, rotation=45 if len(labels) > 5 else 0, ha="right" if len(labels) > 5 else "center")
        sized = report.total.counted[class_name] - report.total.not_sized[class_name]
        ax.set_title(f"{class_name}: {sized} sized, {report.total.not_sized[class_name]} not sized", fontsize=10)
        ax.set_xlabel(f"{report.scheme.name} ({report.scheme.axis}, {report.scheme.unit})")
        ax.set_ylabel("fruit")
        ax.legend(fontsize=8)
    total = sum(report.total.counted.values())
    runs = ", ".join(r.name for r in report.runs)
    fig.suptitle(f"runs: {runs}   N = {total}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)


def write_outputs(report: Report, out: Path, plot: Path | None = None) -> list[Path]:
    """FILE.csv or FILE.json (the other one beside it too) and the PNG (FILE.png unless `plot`)."""
    if out.suffix.lower() not in SUFFIXES:
        raise ConfigError(f"--out: give a .csv or .json file, got {out}")
    paths = [out.with_suffix(".csv"), out.with_suffix(".json"), plot or out.with_suffix(".png")]
    try:
        for p in paths:
            p.parent.mkdir(parents=True, exist_ok=True)
        write_csv(report, paths[0])
        write_json(report, paths[1])
        write_png(report, paths[2])
    except OSError as exc:
        raise SinkError(f"cannot write the export: {exc.strerror or exc}") from None
    return paths
