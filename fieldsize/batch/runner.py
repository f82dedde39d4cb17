"""A whole batch: the inputs expanded, the profile resolved and validated once, each run planned (survey,
skip, refuse), the surveys run here (--jobs) or on a Dask cluster (--cluster), and --out/batch.json
rewritten as each run ends."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from fieldsize import run_lock
from fieldsize.batch.batch_file import BATCH_FILE, BatchFile, RunEntry, earlier_entries
from fieldsize.batch.inputs import expand_inputs
from fieldsize.batch.plan import REFUSE, SURVEY, RunPlan, holds_run, make_plan
from fieldsize.batch.task import ProfileSpec, SurveyTask
from fieldsize.errors import ConfigError, SinkError


class Display(Protocol):
    def planned(self, plans: list[RunPlan], runner: str) -> None: ...
    def started(self, name: str, total: int | None) -> None: ...
    def frame(self, name: str, done: int, fps: float, detections: int) -> None: ...
    def ended(self, entry: RunEntry) -> None: ...


class NoDisplay:
    def planned(self, plans: list[RunPlan], runner: str) -> None:
        pass

    def started(self, name: str, total: int | None) -> None:
        pass

    def frame(self, name: str, done: int, fps: float, detections: int) -> None:
        pass

    def ended(self, entry: RunEntry) -> None:
        pass


@dataclass
class BatchOutcome:
    batch_file: Path
    runs: list[RunEntry]
    interrupted: bool

    def count(self, *statuses: str) -> int:
        return sum(run.status in statuses for run in self.runs)

    @property
    def ok(self) -> bool:
        return not self.interrupted and all(run.ok for run in self.runs)


def resolve_profile(name: str, overrides: Sequence[str]) -> tuple[ProfileSpec, dict[str, Any]]:
    """Load and validate the profile (its shape, every plugin with its options, its calibration gate) in
    the parent, before any survey starts: the spec that travels with each task, and the resolved profile
    as a run's manifest records it (what the resume rule compares)."""
    from fieldsize import profile as profiles
    from fieldsize.calibrate.gate import check_gate
    from fieldsize.sinks.manifest import jsonable

    prof, path = profiles.load(name, overrides)
    profiles.build_plugins(prof)
    profiles.build_tracker(prof)
    if prof.calibration:
        check_gate(prof.calibration, path.parent)
    text = path.read_text(encoding="utf-8")
    return ProfileSpec(str(path.resolve()), text, tuple(overrides)), jsonable(prof.model_dump(mode="json"))


def _where(path: str, cluster: str | None) -> str:
    """A path as a worker is given it: on a cluster absolute (a worker's current folder is its own)."""
    return str(Path(path).expanduser().absolute()) if cluster else path


def _apply(entry: RunEntry, result: dict[str, Any]) -> None:
    entry.status = result.get("status", "failed")
    entry.error = result.get("error")
    if entry.status == "complete" and result.get("manifest_status") not in (None, "complete"):
        entry.status, entry.error = "failed", f"the run's manifest says {result.get('manifest_status')}"
    for key in ("sha256", "frames", "detections", "fruits", "started", "ended"):
        if result.get(key) is not None:
            setattr(entry, key, result[key])
    entry.warnings = list(result.get("warnings") or [])


def run_batch(
    specs: list[str], profile: str, out: Path, *, overrides: Sequence[str] = (), max_frames: int | None = None,
    rerun: bool | None = None, jobs: int | None = None, redo: bool = False, cluster: str | None = None,
    display: Display | None = None, warn: Callable[[str], None] | None = None,
) -> BatchOutcome:
    """Survey every input into a run folder under `out`, holding `out`'s lock (fieldsize.run_lock) for the
    whole batch: a second batch into the same folder is refused naming the first's PID; `warn` is told of
    a lock taken over from a batch that is gone."""
    display = display or NoDisplay()
    if cluster:
        from fieldsize.batch.cluster import require_dask

        require_dask()
    inputs = expand_inputs(specs)
    run_lock.check_free(out)  # before the profile's checks: another batch writing here is told at once
    if holds_run(out):
        raise ConfigError(f"{out} holds a single run: give the batch an --out of its own")
    spec, resolved = resolve_profile(profile, overrides)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SinkError(f"cannot create output folder {out}: {exc.strerror}") from None
    # One batch per folder: a second one would plan from, and rewrite, the batch.json the first is writing.
    with run_lock.hold(out, warn or _log_warning, what="batch"):
        return _run_locked(inputs, spec, resolved, out, max_frames=max_frames, rerun=rerun, jobs=jobs, redo=redo,
                           cluster=cluster, display=display, profile=profile, overrides=overrides)


def _log_warning(text: str) -> None:
    logging.getLogger("fieldsize").warning("warning: %s", text)


def _run_locked(
    inputs: list[str], spec: ProfileSpec, resolved: dict[str, Any], out: Path, *, max_frames: int | None,
    rerun: bool | None, jobs: int | None, redo: bool, cluster: str | None, display: Display, profile: str,
    overrides: Sequence[str],
) -> BatchOutcome:
    from fieldsize.batch.resources import default_jobs

    batch_path = out / BATCH_FILE
    plans = make_plan(inputs, out, resolved, max_frames, redo, earlier_entries(batch_path))
    to_survey = [p for p in plans if p.action == SURVEY]
    jobs = jobs or default_jobs(len(to_survey))
    runner = f"dask {cluster}" if cluster else f"local ({min(jobs, max(len(to_survey), 1))} jobs)"
    batch = BatchFile(batch_path, profile, list(overrides), runner, [p.entry for p in plans])
    for plan in plans:
        if plan.action == REFUSE:
            plan.entry.status, plan.entry.error = "refused", plan.note
    batch.save()
    display.planned(plans, runner)
    entries = {p.entry.name: p.entry for p in plans}
    tasks = [SurveyTask(p.entry.name, _where(p.entry.input, cluster), _where(p.entry.folder, cluster), spec,
                        max_frames, rerun, redo) for p in to_survey]
    for task in tasks:
        entries[task.name].status = "running" if cluster else "pending"

    def on_result(task: SurveyTask, result: dict[str, Any]) -> None:
        entry = entries[task.name]
        _apply(entry, result)
        batch.save()
        display.ended(entry)

    def on_event(event: tuple[Any, ...]) -> None:
        if event[0] == "start":
            entries[event[1]].status = "running"
            display.started(event[1], event[2])
        elif event[0] == "frame":
            display.frame(event[1], event[2], event[3], event[4])

    finished = True
    try:
        if tasks and cluster:
            from fieldsize.batch.cluster import run_on_cluster

            finished = run_on_cluster(cluster, tasks, on_result)
        elif tasks:
            from fieldsize.batch.local import run_local

            finished = run_local(tasks, jobs, on_event, on_result)
    except BaseException:  # Ctrl-C before the workers took over, an unreachable scheduler: say so in batch.json
        for entry in batch.runs:
            if entry.status in ("pending", "running"):
                entry.status, entry.error = "interrupted", "not finished: the batch stopped before it"
        batch.end("interrupted")
        raise
    outcome = BatchOutcome(batch_path, batch.runs, interrupted=not finished)
    batch.end("interrupted" if outcome.interrupted else "complete" if outcome.ok else "failed")
    return outcome
