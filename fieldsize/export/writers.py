"""Writing an export: FILE.csv (one row per fruit class x size class), FILE.json (everything) or a PNG/SVG
histogram (bars: expected counts, error bars: their SD, dots: hard counts, diamonds: a reference sample).

Exactly the files asked for are written, each in the format of its suffix (the named one, its siblings
listed in `also`, and `plot`); an existing file is replaced only with `overwrite`, and nothing is written
when one would be refused. CSV numbers have fixed decimals for their quantity (mm 2, g 1, shares 4,
expected counts 2), and what rounds to zero is written 0 (no 3.761e-71).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from fieldsize.errors import ConfigError, SinkError
from fieldsize.export.report import ALL, Report
from fieldsize.export.stats import PERCENTILES

CSV_COLUMNS = (
    "class_name", "size_class", "axis", "unit", "lower", "upper", "count", "share", "expected_count",
    "expected_count_sd", "reference_count", "mean", "sd", "ci95_low", "ci95_high", *(f"p{p}" for p in PERCENTILES), "sample_size",
    "total_mass_g", "not_sized", "source",
)
FORMATS = ("csv", "json", "png", "svg")
PLOT_FORMATS = ("png", "svg")
SUFFIXES = tuple(f".{f}" for f in FORMATS)
# decimals of the CSV's float columns; "unit": 2 for mm, 1 for g; None: an integer column
DECIMALS: dict[str, int | str] = {
    "share": 4, "expected_count": 2, "expected_count_sd": 2, "total_mass_g": 1,
    **{c: "unit" for c in ("lower", "upper", "mean", "sd", "ci95_low", "ci95_high", *(f"p{p}" for p in PERCENTILES))},
}
UNIT_DECIMALS = {"mm": 2, "g": 1}
BOUNDS = ("lower", "upper")  # class bounds lose trailing zeros: 35, 82.5
PANEL_INCHES = (6.0, 4.5)
DPI = 100


def _fixed(value: float, decimals: int, strip: bool = False) -> str:
    """`value` with `decimals` decimals; 0 for what rounds to zero (no -0.00, no 1e-71); '' when undefined."""
    if not math.isfinite(value):
        return ""
    text = f"{value:.{decimals}f}"
    if float(text) == 0:
        return "0"
    if strip and "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def _cell(value: Any, column: str = "", unit: str = "mm") -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        decimals = DECIMALS.get(column, 4)
        if decimals == "unit":
            decimals = UNIT_DECIMALS.get(unit, 2)
        return _fixed(value, int(decimals), strip=column in BOUNDS)
    return str(value)


def write_csv(report: Report, path: Path) -> None:
    lines = [list(CSV_COLUMNS)]
    for row in report.total.rows:
        d = row.to_dict()
        d.update(axis=report.scheme.axis, unit=report.scheme.unit, source=report.source)
        d["not_sized"] = report.total.not_sized[row.class_name] if row.size_class == ALL else None
        lines.append([_cell(d.get(c), c, report.scheme.unit) for c in CSV_COLUMNS])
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
    # No MPLCONFIGDIR of our own: matplotlib keeps its font cache in the user's ~/.cache/matplotlib (or
    # MPLCONFIGDIR when the user sets it), and where that cannot be written it makes a private temporary
    # folder and removes it at exit. (A fixed folder under /tmp was shared by every user of the machine.)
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
    source = "" if report.source == "fruits" else f"   (fruit: {report.source}, one per trusted detection)"
    fig.suptitle(f"runs: {runs}   N = {total}{source}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)


def _format(path: Path) -> str:
    return path.suffix.lower().lstrip(".")


def parse_also(text: str | None) -> tuple[str, ...]:
    """'json,png' -> ('json', 'png'); every name one of FORMATS."""
    names = tuple(dict.fromkeys(n.strip().lower().lstrip(".") for n in (text or "").split(",") if n.strip()))
    unknown = [n for n in names if n not in FORMATS]
    if unknown:
        raise ConfigError(f"--also: unknown format '{unknown[0]}', choose from {','.join(FORMATS)}")
    return names


def output_paths(out: Path, plot: Path | None = None, also: tuple[str, ...] = ()) -> list[Path]:
    """The files an export writes: `out`, FILE.<fmt> for each of `also`, and `plot`; each once."""
    if _format(out) not in FORMATS:
        raise ConfigError(f"--out: give a .csv, .json, .png or .svg file, got {out}")
    if plot is not None and _format(plot) not in PLOT_FORMATS:
        raise ConfigError(f"--plot: give a .png or .svg file, got {plot}")
    paths: list[Path] = []
    for p in [out, *(out.with_suffix(f".{f}") for f in also), *([plot] if plot else [])]:
        if p.resolve() not in {q.resolve() for q in paths}:
            paths.append(p)
    return paths


def refuse_existing(paths: list[Path]) -> None:
    """One line naming the outputs that exist already (the export then writes nothing)."""
    existing = [str(p) for p in paths if p.exists()]
    if existing:
        raise ConfigError(f"{', '.join(existing)} exist{'s' if len(existing) == 1 else ''}: "
                          "give --overwrite to replace, or another --out")


WRITERS = {"csv": write_csv, "json": write_json, "png": write_png, "svg": write_png}


def write_outputs(
    report: Report, out: Path, plot: Path | None = None, also: tuple[str, ...] = (), overwrite: bool = False
) -> list[Path]:
    """`out` in the format of its suffix (.csv, .json, .png, .svg), FILE.<fmt> beside it for each format in
    `also`, and the histogram at `plot`; nothing when one of them exists and not `overwrite`."""
    paths = output_paths(out, plot, also)
    if not overwrite:
        refuse_existing(paths)
    try:
        for p in paths:
            p.parent.mkdir(parents=True, exist_ok=True)
            WRITERS[_format(p)](report, p)
    except OSError as exc:
        raise SinkError(f"cannot write the export: {exc.strerror or exc}") from None
    return paths
