"""Each input's run folder under --out, and what the batch does with it.

A run folder is named after its input (the file's stem, the folder's name), made unique with `-2`, `-3`,
...; an input surveyed by an earlier batch into --out keeps its folder. A folder whose manifest says
`complete`, made from the same input (sha256), profile and fieldsize version, is skipped; with other ones it
is refused (`--redo` replaces it: a complete run is never replaced silently). A folder holding an unfinished
run (interrupted, failed, a worker lost) is surveyed again from the start, its files replaced."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fieldsize
from fieldsize.batch.batch_file import RunEntry
from fieldsize.sinks.manifest import describe_input

SURVEY, SKIP, REFUSE = "survey", "skip", "refuse"


@dataclass
class RunPlan:
    entry: RunEntry
    action: str  # SURVEY, SKIP or REFUSE
    note: str | None = None  # why: an unfinished run redone, a complete one kept, a difference found

    @property
    def folder(self) -> Path:
        return Path(self.entry.folder)


def run_name(input_spec: str) -> str:
    path = Path(input_spec.rstrip("/\\")).expanduser()
    stem = path.name if path.is_dir() else path.stem
    return re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "run"


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The run's manifest.json, or None when there is none or it cannot be read as a JSON object."""
    try:
        data = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def holds_run(folder: Path) -> bool:
    from fieldsize.survey import RUN_MARKERS

    return any((folder / name).exists() for name in RUN_MARKERS)


def _same_input(manifest: dict[str, Any] | None, input_spec: str) -> bool:
    recorded = (manifest or {}).get("input", {}).get("path")
    if not isinstance(recorded, str):
        return False
    return Path(recorded).expanduser().resolve() == Path(input_spec).expanduser().resolve()


def _normal(value: Any) -> Any:
    return json.loads(json.dumps(value, sort_keys=True))


def choose_folders(inputs: list[str], out: Path, earlier: dict[str, dict[str, Any]]) -> list[tuple[str, str]]:
    """(input, run folder name) for each input: the earlier batch's name, else one after the input, unique
    in this batch and not a folder holding another input's run."""
    taken: set[str] = set()
    chosen: dict[str, str] = {}
    for spec in inputs:  # the earlier batch's names first, so that a new input cannot take one of them
        name = earlier.get(str(Path(spec).expanduser().resolve()), {}).get("name")
        if isinstance(name, str) and name and "/" not in name and name not in taken:
            chosen[spec] = name
            taken.add(name)
    for spec in inputs:
        if spec in chosen:
            continue
        base = run_name(spec)
        name, n = base, 1
        while name in taken or (holds_run(out / name) and not _same_input(read_manifest(out / name), spec)):
            n += 1
            name = f"{base}-{n}"
        chosen[spec] = name
        taken.add(name)
    return [(spec, chosen[spec]) for spec in inputs]


def plan_run(
    spec: str, folder: Path, name: str, profile: dict[str, Any], max_frames: int | None, redo: bool,
    earlier: dict[str, Any] | None, hash_input: Callable[[str], dict[str, Any]] = describe_input,
) -> RunPlan:
    entry = RunEntry(name=name, input=spec, folder=str(folder), max_frames=max_frames)
    if not holds_run(folder):
        return RunPlan(entry, SURVEY)
    manifest = read_manifest(folder)
    status = (manifest or {}).get("status", "no manifest")
    if status != "complete":
        return RunPlan(entry, SURVEY, f"its earlier run is not finished ({status}): surveyed again, its files replaced")
    if redo:
        return RunPlan(entry, SURVEY, "--redo: its complete earlier run is replaced")
    assert manifest is not None
    differs = []
    recorded_input = manifest.get("input") or {}
    current = hash_input(spec)  # only for a complete run: the one hash of this input in this invocation
    entry.sha256 = current.get("sha256")
    if recorded_input.get("sha256") is None or recorded_input.get("sha256") != current.get("sha256"):
        differs.append("input (sha256)")
    if _normal(manifest.get("profile")) != _normal(profile):
        differs.append("profile")
    if (manifest.get("software") or {}).get("fieldsize") != fieldsize.__version__:
        differs.append("fieldsize version")
    if earlier is not None and earlier.get("max_frames") != max_frames:
        differs.append("--max-frames")
    if differs:
        return RunPlan(entry, REFUSE, f"{folder} holds a complete run made with another {', '.join(differs)}: "
                                      "give --redo to replace it")
    entry.status = "skipped"
    stats = manifest.get("stats") or {}
    entry.frames = manifest.get("frames")
    entry.detections = manifest.get("detections")
    entry.fruits = stats.get("fruits") if isinstance(stats, dict) else None
    entry.started, entry.ended = manifest.get("start_time"), manifest.get("end_time")
    return RunPlan(entry, SKIP, "complete before, same input, profile and version")


def absolute_input(spec: str) -> str:
    """An input that is a path, made absolute (so that batch.json and the runs' manifests name it whatever
    the folder a later invocation starts in); anything else (`live`) as given."""
    path = Path(spec).expanduser()
    return str(path.absolute()) if path.exists() else spec


def make_plan(
    inputs: list[str], out: Path, profile: dict[str, Any], max_frames: int | None, redo: bool,
    earlier: dict[str, dict[str, Any]],
) -> list[RunPlan]:
    plans = []
    inputs = [absolute_input(spec) for spec in inputs]
    for spec, name in choose_folders(inputs, out, earlier):
        before = earlier.get(str(Path(spec).expanduser().resolve()))
        plans.append(plan_run(spec, out / name, name, profile, max_frames, redo, before))
    return plans
