"""A batch's progress on stderr: on a terminal a bar per running survey and one for the batch with its ETA;
elsewhere (a log, a pipe) a line as each run starts and ends, and every tenth of a run's frames."""

from __future__ import annotations

import math
import threading
import time
from types import TracebackType
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.markup import escape

from fieldsize.cli.progress import _clock

if TYPE_CHECKING:
    from fieldsize.batch.batch_file import RunEntry
    from fieldsize.batch.plan import RunPlan


def describe_end(entry: RunEntry) -> str:
    if entry.status in ("complete", "skipped"):
        fruit = f", {entry.fruits} fruit" if entry.fruits is not None else ""
        return f"{entry.status}: {entry.frames} frames, {entry.detections} detections{fruit}"
    return f"{entry.status}: {entry.error}" if entry.error else entry.status


class BatchProgress:
    def __init__(self, console: Console, quiet: bool = False) -> None:
        self.console = console
        self.quiet = quiet
        self.plain = not console.is_terminal
        self.total_runs = 0
        self.ended_runs = 0
        self.fraction: dict[str, float] = {}  # running run -> share of its frames done
        self.totals: dict[str, int | None] = {}
        self.printed: dict[str, float] = {}
        self.start = time.monotonic()
        self.lock = threading.Lock()
        self._bar: Any = None
        self._overall: Any = None
        self._tasks: dict[str, Any] = {}

    def __enter__(self) -> BatchProgress:
        if not self.quiet and not self.plain:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"), TextColumn("ETA"), TimeRemainingColumn(),
                console=self.console, transient=True,
            )
            self._bar.__enter__()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._bar is not None:
            self._bar.__exit__(exc_type, exc, tb)

    def _print(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False, emoji=False)

    def planned(self, plans: list[RunPlan], runner: str) -> None:
        from fieldsize.batch.plan import SURVEY

        surveyed = [p for p in plans if p.action == SURVEY]
        self.total_runs = len(surveyed)
        self._print(f"batch: {len(plans)} inputs, {len(surveyed)} to survey on {runner}")
        for plan in plans:  # even when quiet: a run replaced, kept or refused is never passed over in silence
            if plan.note:
                self._print(f"{plan.entry.name}: {plan.note}")
        if self._bar is not None:
            self._overall = self._bar.add_task("[bold]batch", total=max(self.total_runs, 1), info="")

    def started(self, name: str, total: int | None) -> None:
        with self.lock:
            self.totals[name] = total
            self.fraction[name] = 0.0
            if self._bar is not None:
                self._tasks[name] = self._bar.add_task(escape(name), total=total, info="")
            elif not self.quiet:
                self._print(f"{name}: started ({total if total is not None else 'unknown'} frames)")

    def frame(self, name: str, done: int, fps: float, detections: int) -> None:
        with self.lock:
            if name not in self.fraction:
                return  # ended already
            total = self.totals.get(name)
            if total:
                self.fraction[name] = min(1.0, done / total)
            fps_text = "-" if math.isnan(fps) else f"{fps:.1f}"
            if self._bar is not None:
                self._bar.update(self._tasks[name], completed=done, info=f"{fps_text} frames/s {detections} det.")
                self._bar.update(self._overall, completed=self.ended_runs + sum(self.fraction.values()))
            elif not self.quiet and total and self.fraction[name] - self.printed.get(name, 0.0) >= 0.1:
                self.printed[name] = self.fraction[name]
                self._print(f"{name}: {done}/{total} frames ({100 * done // total}%), {fps_text} frames/s")

    def ended(self, entry: RunEntry) -> None:
        with self.lock:
            self.fraction.pop(entry.name, None)
            self.ended_runs += 1
            if self._bar is not None:
                task = self._tasks.pop(entry.name, None)
                if task is not None:
                    self._bar.remove_task(task)
                self._bar.update(self._overall, completed=self.ended_runs + sum(self.fraction.values()))
            if self.quiet and entry.ok:
                return
            self._print(f"{entry.name}: {describe_end(entry)}")
            if self._bar is None and not self.quiet and self.total_runs:
                self._print(f"batch: {self.ended_runs}/{self.total_runs} runs ended{self._eta()}")

    def _eta(self) -> str:
        done = self.ended_runs + sum(self.fraction.values())
        left = self.total_runs - done
        if done <= 0 or left <= 0:
            return ""
        return f", ETA {_clock((time.monotonic() - self.start) / done * left)}"
