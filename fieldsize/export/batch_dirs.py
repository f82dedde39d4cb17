"""Batch folders among `fieldsize export`'s arguments: a folder holding batch.json (written by a `fieldsize
survey` of several inputs) stands for its run folders, in the batch's order.

A run folder of the batch that holds no run (the survey failed before writing anything) is left out with a
note; one that holds an unfinished run is exported, and the export warns about it as about any such run.
A run reached twice (a batch folder and one of its runs, or two batch folders naming the same) is counted
once, with a note; a run folder given twice by itself is still refused by read_runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fieldsize.batch.batch_file import BATCH_FILE, read_batch

RUN_FILES = ("fruits.csv", "detections.csv")  # what export reads a run from


@dataclass
class Expanded:
    runs: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    batches: dict[Path, list[Path]] = field(default_factory=dict)  # batch folder -> its runs exported


def is_batch_dir(path: Path) -> bool:
    return (path / BATCH_FILE).is_file() and not any((path / name).is_file() for name in RUN_FILES)


def _holds_run(path: Path) -> bool:
    return any((path / name).is_file() for name in RUN_FILES)


def batch_runs(batch_dir: Path) -> tuple[list[Path], list[str]]:
    """The run folders a batch folder lists, and a note for each left out."""
    data = read_batch(batch_dir / BATCH_FILE) or {"runs": []}
    runs, notes = [], []
    for entry in data["runs"]:
        name = entry.get("name") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
            notes.append(f"{batch_dir / BATCH_FILE}: a run without a usable name left out")
            continue
        folder = batch_dir / name  # the name under the batch folder: the folder stays valid when moved
        if _holds_run(folder):
            runs.append(folder)
        else:
            why = entry.get("error") or entry.get("status") or "no run files"
            notes.append(f"{folder}: not exported, the batch's survey of {entry.get('input')} left no run ({why})")
    return runs, notes


def expand_batch_dirs(paths: list[Path]) -> Expanded:
    """`paths` with every batch folder replaced by its run folders; each run once."""
    expanded = Expanded()
    direct = {Path(p).resolve() for p in paths if not is_batch_dir(Path(p))}
    taken: set[Path] = set()
    for path in map(Path, paths):
        if not is_batch_dir(path):
            expanded.runs.append(path)  # given twice by itself: read_runs refuses it, as before
            taken.add(path.resolve())
            continue
        runs, notes = batch_runs(path)
        expanded.notes.extend(notes)
        expanded.batches[path] = []
        for run in runs:
            key = run.resolve()
            if key in taken or key in direct:
                expanded.notes.append(f"{run}: reached twice (batch {path} and given again), counted once")
                continue
            taken.add(key)
            expanded.runs.append(run)
            expanded.batches[path].append(run)
    return expanded
