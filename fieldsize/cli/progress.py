"""The survey's progress on stderr: a bar with the frame count and time left on a terminal; elsewhere (a log
file, a pipe, CI) a plain line every `PLAIN_EVERY` frames or every tenth of the input, whichever comes first."""

from __future__ import annotations

import math
from types import TracebackType
from typing import Any

from rich.console import Console

PLAIN_EVERY = 50  # frames between two plain lines, at most


def expected_frames(info: dict[str, Any], max_frames: int | None = None) -> int | None:
    """How many frames the survey will measure, when the source knows: a folder's frame pairs, a .db3
    recording's colour frames; never more than `max_frames`. None: unknown (a .bag, a live camera)."""
    total = info.get("frames", info.get("recorded_color_frames"))
    total = int(total) if isinstance(total, int) and total > 0 else None
    if max_frames is not None:
        total = max_frames if total is None else min(total, max_frames)
    return total


def _clock(seconds: float) -> str:
    seconds = max(0, round(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


class SurveyProgress:
    """`start(total)` once the input is open, `advance(fps, detections)` per frame; used as `with`."""

    def __init__(self, console: Console, quiet: bool = False) -> None:
        self.console = console
        self.quiet = quiet
        self.plain = not console.is_terminal
        self.total: int | None = None
        self.done = 0
        self.fps = math.nan
        self.detections = 0
        self._printed = 0  # frames done at the last plain line
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> SurveyProgress:
        if not self.quiet and not self.plain:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]survey"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[fps]:.1f} frames/s  {task.fields[dets]} detections"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=self.console,
                transient=True,
            )
            self._bar.__enter__()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._bar is not None:
            self._bar.__exit__(exc_type, exc, tb)
        elif not self.quiet and self.plain and self.done > self._printed:
            self._line()

    def start(self, total: int | None) -> None:
        self.total = total
        if self._bar is not None:
            self._task = self._bar.add_task("survey", total=total, fps=0.0, dets=0)

    def advance(self, fps: float, detections: int) -> None:
        self.done += 1
        self.fps = fps
        self.detections = detections
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, advance=1, fps=0.0 if math.isnan(fps) else fps, dets=detections)
        elif not self.quiet and self.plain and (self.done - self._printed >= self._every() or self.done == self.total):
            self._line()

    def _every(self) -> int:
        if self.total is None:
            return PLAIN_EVERY
        return max(1, min(PLAIN_EVERY, math.ceil(self.total / 10)))

    def _line(self) -> None:
        self._printed = self.done
        fps = "-" if math.isnan(self.fps) else f"{self.fps:.1f}"
        if self.total is None:
            count = f"{self.done} frames"
            eta = ""
        else:
            count = f"{self.done}/{self.total} frames ({100 * self.done // max(self.total, 1)}%)"
            left = max(self.total - self.done, 0)
            eta = f", ETA {_clock(left / self.fps)}" if not math.isnan(self.fps) and self.fps > 0 else ""
        self.console.print(f"survey: {count}, {fps} frames/s, {self.detections} detections{eta}",
                           markup=False, highlight=False, emoji=False)
