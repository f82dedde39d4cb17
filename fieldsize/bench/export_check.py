"""Export benchmark: the size distribution `fieldsize export` gives for two synthetic rows against the true
sizes of the same fruit (issue 5).

Each row is surveyed with the profile; every sized fruit of fruits.csv is tied to its truth fruit
(fieldsize.bench.counting.survey_row), whose true height and width form the reference sample. The export
of both runs, with that sample as `--reference`, then shows per size class the measured count, the
expected count and its SD from the per-fruit 95% intervals, and the true count.
"""

from __future__ import annotations

import csv
import os
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from fieldsize.bench.accuracy import synth_recording
from fieldsize.bench.counting import survey_row
from fieldsize.export import build_report, choose_scheme, read_runs, write_outputs
from fieldsize.export.reference import read_reference
from fieldsize.export.report import ALL, Report


@dataclass
class ExportCheck:
    report: Report
    outputs: list[Path]  # the export's CSV, JSON and PNG
    sized: int
    counted: int

    def within(self, sds: float = 2.0) -> tuple[int, int]:
        """Size classes whose true count lies within `sds` SD of the expected count."""
        rows = [r for r in self.report.total.rows if r.size_class != ALL]
        ok = sum(abs(r.expected - r.reference_count) <= sds * r.expected_sd + 1e-9 for r in rows)
        return ok, len(rows)


def check_export(seeds: list[int], frames: int, profile_name: str, work: Path, out: Path) -> ExportCheck:
    runs, reference_rows, counted = [], [], 0
    for seed in seeds:
        run = work / f"row{seed}"
        if run.exists():
            shutil.rmtree(run)
        row = survey_row(synth_recording("row", seed, frames), profile_name, run)
        counted += len(row.fruits)
        for fruit, owner in zip(row.fruits, row.owners):
            if owner is not None and fruit.sized:
                h, w = row.true_size[owner]
                reference_rows.append((fruit.class_name, h, w))
        runs.append(run)
    reference = work / "truth_of_sized_fruit.csv"
    with open(reference, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(("class_name", "height_mm", "width_mm"))
        writer.writerows(reference_rows)
    loaded = read_runs(runs)
    scheme = choose_scheme(loaded, None, None, None)
    classes = sorted({f.class_name for r in loaded for f in r.fruits})
    report = build_report(loaded, scheme, 2.0, read_reference(reference, classes), reference.name)
    outputs = write_outputs(report, out, also=("csv", "json", "png"), overwrite=True)  # a benchmark reruns
    return ExportCheck(report, outputs, len(reference_rows), counted)


def markdown(check: ExportCheck, seeds: list[int], frames: int, profile_name: str, command: str) -> str:
    scheme = check.report.scheme
    ok, n = check.within()
    lines = [
        "# Export against the truth", "", f"Command: `{command}`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, {time.strftime('%Y-%m-%d')}. Synthetic `row` "
        f"recordings of {frames} frames, seeds {', '.join(map(str, seeds))}, profile `{profile_name}`: "
        f"{check.counted} fruit counted, {check.sized} sized and tied to a truth fruit. Scheme `{scheme.name}` "
        f"({scheme.axis}, {scheme.unit}). True count: the sized fruit's true {scheme.axis} in each class (the "
        "reference sample). Expected count and SD: from each fruit's 95% interval.", "",
        f"![export histogram]({check.outputs[2].name})", "",
        "| fruit class | size class | measured count | expected count | SD | true count | within 2 SD |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for r in check.report.total.rows:
        if r.size_class == ALL:
            continue
        inside = abs(r.expected - r.reference_count) <= 2 * r.expected_sd + 1e-9
        lines.append(f"| {r.class_name} | {r.size_class} | {r.count} | {r.expected:.2f} | {r.expected_sd:.2f} | "
                     f"{r.reference_count} | {'yes' if inside else 'no'} |")
    lines += ["", f"{ok} of {n} size classes within 2 SD of the true count."]
    return "\n".join(lines) + "\n"
