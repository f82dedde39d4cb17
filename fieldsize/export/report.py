"""The export's content: per fruit class and size class, counts, shares and statistics, over all runs and
per run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldsize.errors import ConfigError
from fieldsize.export.runs import FruitRecord, Run
from fieldsize.export.schemes import Scheme, graded_values
from fieldsize.export.stats import Summary, hard_classes, membership, summarize

ALL = "all"


@dataclass
class ClassRow:
    """One fruit class x size class (size_class ALL: the whole fruit class)."""

    class_name: str
    size_class: str
    lower: float
    upper: float
    count: int  # hard count: fruit whose measured value is in the class
    share: float  # of the sized fruit of the fruit class
    expected: float  # sum of the fruit's probabilities of being in the class
    expected_sd: float
    summary: Summary
    reference_count: int | None = None  # fruit of the reference sample in the class

    def to_dict(self) -> dict[str, Any]:
        return {
            "class_name": self.class_name, "size_class": self.size_class, "lower": self.lower,
            "upper": self.upper if math.isfinite(self.upper) else None, "count": self.count, "share": self.share,
            "expected_count": self.expected, "expected_count_sd": self.expected_sd,
            "reference_count": self.reference_count, **self.summary.to_dict(),
        }


@dataclass
class Table:
    rows: list[ClassRow]
    counted: dict[str, int]  # fruit per class, sized or not
    not_sized: dict[str, int]  # counted but not sized (or without a value on the axis)

    def to_dict(self) -> dict[str, Any]:
        return {
            "counted": self.counted, "not_sized": self.not_sized, "rows": [r.to_dict() for r in self.rows],
        }


@dataclass
class Report:
    scheme: Scheme
    error: float
    runs: list[Run]
    total: Table
    per_run: dict[str, Table] = field(default_factory=dict)
    reference: str | None = None  # the reference sample's file
    reference_problems: list[str] = field(default_factory=list)  # what was left out of it

    @property
    def source(self) -> str:
        """Where the fruit came from: fruits (fruits.csv), detections (detections.csv, one fruit per trusted
        detection), or mixed (some runs each)."""
        sources = {r.source for r in self.runs}
        return sources.pop() if len(sources) == 1 else "mixed"

    def notes(self) -> list[str]:
        """One line per run whose fruit did not come from fruits.csv."""
        return [n for n in (r.note() for r in self.runs) if n]

    def warnings(self) -> list[str]:
        """One line per run whose survey did not finish (interrupted, failed, or never ended), and one per
        thing left out of a run's or the reference's files (a cut last row, impossible sizes)."""
        unfinished = [f"{r.path} did not finish (manifest status: {r.status}): only what it measured is exported"
                      for r in self.runs if not r.finished]
        return unfinished + [line for r in self.runs for line in r.problems] + self.reference_problems

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "notes": self.notes(),
            "warnings": self.warnings(),
            "inputs": {
                "runs": [str(r.path) for r in self.runs],
                "sources": {r.name: r.source for r in self.runs},
                "status": {r.name: r.status for r in self.runs},
                "profiles": {r.name: r.profile.get("name") for r in self.runs},
                "scheme": self.scheme.name, "axis": self.scheme.axis, "unit": self.scheme.unit,
                "classes": [
                    {"name": c.name, "lower": c.lower, "upper": c.upper if math.isfinite(c.upper) else None}
                    for c in self.scheme.classes
                ],
                "error": self.error,
                "reference": self.reference,
            },
            "total": self.total.to_dict(),
            "per_run": {name: table.to_dict() for name, table in self.per_run.items()},
        }


def tabulate(
    fruits: list[FruitRecord], scheme: Scheme, error: float, reference: list[FruitRecord] | None = None
) -> Table:
    rows: list[ClassRow] = []
    counted: dict[str, int] = {}
    not_sized: dict[str, int] = {}
    for class_name in sorted({f.class_name for f in fruits}):
        group = [f for f in fruits if f.class_name == class_name]
        values, sigmas = graded_values(group, scheme)
        masses = np.array([f.mass_g for f in group], float)
        ok = np.isfinite(values)
        counted[class_name], not_sized[class_name] = len(group), int((~ok).sum())
        v, s, m = values[ok], sigmas[ok], masses[ok]
        probs = membership(v, s, scheme)
        hard = hard_classes(v, scheme)
        n = int(ok.sum())
        reference_counts = _reference_counts(reference, class_name, scheme)
        rows.append(ClassRow(class_name, ALL, 0.0, math.inf, n, 1.0 if n else math.nan, float(n), 0.0,
                             summarize(v, m, error), None if reference_counts is None else int(reference_counts.sum())))
        for k, size_class in enumerate(scheme.classes):
            inside = hard == k
            p = probs[:, k]
            rows.append(
                ClassRow(
                    class_name, size_class.name, size_class.lower, size_class.upper, int(inside.sum()),
                    float(inside.sum() / n) if n else math.nan, float(p.sum()), float(math.sqrt((p * (1 - p)).sum())),
                    summarize(v[inside], m[inside], error),
                    None if reference_counts is None else int(reference_counts[k]),
                )
            )
    return Table(rows, counted, not_sized)


def _reference_counts(reference: list[FruitRecord] | None, class_name: str, scheme: Scheme) -> np.ndarray | None:
    if reference is None:
        return None
    values, _ = graded_values([f for f in reference if f.class_name == class_name], scheme)
    values = values[np.isfinite(values)]
    return np.bincount(hard_classes(values, scheme), minlength=len(scheme.classes))


def build_report(
    runs: list[Run], scheme: Scheme, error: float, reference: list[FruitRecord] | None = None,
    reference_name: str | None = None,
) -> Report:
    """The report of `runs`; a `reference` sample is counted per class beside the total (not per run)."""
    fruits = [f for run in runs for f in run.fruits]
    if scheme.axis == "mass" and not any(math.isfinite(f.mass_g) for f in fruits):
        sized = sum(math.isfinite(f.height_mm) and math.isfinite(f.width_mm) for f in fruits)
        if not sized:
            raise ConfigError(f"the runs have no mass_g: none of their {len(fruits)} fruit is sized, so none can "
                              "be weighed (grading by mass needs sized fruit)")
        raise ConfigError("the runs have no mass_g: grading by mass needs a profile with a mass model")
    per_run = {run.name: tabulate(run.fruits, scheme, error) for run in runs}
    return Report(scheme, error, runs, tabulate(fruits, scheme, error, reference), per_run, reference_name,
                  list(getattr(reference, "problems", [])))
