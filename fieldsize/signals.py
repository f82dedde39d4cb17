"""Stopping a survey cleanly on SIGINT, SIGTERM or SIGHUP (`SurveySignals`).

A survey is told to stop by Ctrl-C at a terminal, by SIGTERM from `kill`, `timeout`, systemd or docker,
and by SIGHUP when its ssh link drops. While a survey runs, all three are taken alike: the signal is
noted, the frame in flight is finished and handed to every sink, and `Interrupted` is raised between
frames, so that the survey's end (the final fruit table, fruits.csv, the recording's footer, the
manifest's status `interrupted (SIGTERM)`) runs as after any interrupt, with every output at the same
frame. Only while the survey waits for its next frame (`interruptible`) is it raised at once, so that a
source that waits for ever can be stopped too.

A second signal exits at once with 128 + its number, after the cheap steps registered with `on_exit_now`
(the manifest's status, the run folder's lock, half-written temporary files): what is on disk stays
readable, and no interpreter shutdown (nor its threading traceback) follows. It does so even while the
main thread is stuck in a library's C code that released the GIL, where no Python handler runs: a
watcher thread reads the signals from `signal.set_wakeup_fd`. Once the survey's end is written
(`end_written`) nothing is left to save, and a signal takes its default action, which no C code can
hold up (librealsense stopping a playback can deadlock while holding the GIL).

A job started with `&` by a script inherits SIGINT ignored; a survey takes it anyway (that is what
`kill -INT` from the script means). An ignored SIGHUP (`nohup`) or SIGTERM stays ignored.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any

NAMES = ("SIGINT", "SIGTERM", "SIGHUP")  # those of them the platform has (Windows lacks SIGHUP)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """A survey stopped by a signal, between two frames: Ctrl-C's KeyboardInterrupt, with the signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum

    @property
    def status(self) -> str:
        return f"interrupted ({signal_name(self.signum)})"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def interrupt_status(exc: KeyboardInterrupt) -> str:
    """The manifest's status for an interrupt: `interrupted (SIGTERM)`, or plain `interrupted`."""
    return exc.status if isinstance(exc, Interrupted) else "interrupted"


class _Interruptible:
    def __init__(self, owner: SurveySignals) -> None:
        self.owner = owner

    def __enter__(self) -> None:
        owner = self.owner
        owner._immediate += 1
        if owner.received is not None:  # noted while a frame was in flight: this is the frame boundary
            owner._immediate -= 1
            raise Interrupted(owner.received)

    def __exit__(self, *exc: object) -> None:
        self.owner._immediate -= 1


class SurveySignals:
    """While entered (in the main thread): SIGINT, SIGTERM and SIGHUP stop the survey between frames;
    a second one exits at once. The previous handlers are restored on exit, and a signal noted but not
    yet raised (during the survey's end) is raised then, once the end is written."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._immediate = 0
        self._previous: dict[int, Any] = {}
        self._exit_steps: list[Callable[[int], None]] = []
        self._exiting = threading.Lock()
        self._wakeup: tuple[int, int] | None = None  # the pipe the watcher reads
        self._previous_wakeup = -1
        self._delivered = 0  # signals of ours the watcher has seen
        self._first_delivered: int | None = None

    def __enter__(self) -> SurveySignals:
        for name in NAMES:
            signum = getattr(signal, name, None)
            if signum is None:
                continue
            previous = signal.getsignal(signum)
            if previous is signal.SIG_IGN and signum != signal.SIGINT:
                continue  # nohup's SIGHUP (or a SIGTERM the caller ignores) is the caller's choice
            self._previous[signum] = previous
            signal.signal(signum, self._handle)
        self._start_watcher()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop_watcher()
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        self._exit_steps.clear()
        if exc is None and self.received is not None:
            raise Interrupted(self.received)

    def _start_watcher(self) -> None:
        read_end, write_end = os.pipe()
        os.set_blocking(write_end, False)
        try:
            self._previous_wakeup = signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
        except (ValueError, OSError):
            os.close(read_end)
            os.close(write_end)
            return  # the Python handler alone, then
        self._wakeup = (read_end, write_end)
        threading.Thread(target=self._watch, args=(read_end,), name="fieldsize-signals", daemon=True).start()

    def _stop_watcher(self) -> None:
        if self._wakeup is None:
            return
        read_end, write_end = self._wakeup
        self._wakeup = None
        signal.set_wakeup_fd(self._previous_wakeup)
        os.close(write_end)  # the watcher reads the end of the pipe, and its read end is closed there

    def _watch(self, read_end: int) -> None:
        """The C-level record of each signal, read while the main thread may be stuck: the second exits."""
        try:
            while data := os.read(read_end, 64):
                for signum in data:
                    if signum in self._previous:
                        self._delivered += 1
                        if self._delivered == 1:
                            self._first_delivered = signum
                        else:
                            self._exit_now(signum)
        except OSError:
            pass
        finally:
            os.close(read_end)

    @property
    def first(self) -> int | None:
        """The first signal, whether the handler or the watcher saw it first."""
        return self.received if self.received is not None else self._first_delivered

    def end_written(self) -> None:
        """The survey's end is on disk: from now on a signal ends the process at once (its default action)."""
        for signum in self._previous:
            signal.signal(signum, signal.SIG_DFL)

    def interruptible(self) -> _Interruptible:
        """A region (waiting for the next frame, hashing the input) where a signal is raised at once;
        entering it raises a signal noted before."""
        return _Interruptible(self)

    def on_exit_now(self, step: Callable[[int], None]) -> None:
        """`step(signum)` runs before a second signal's immediate exit; it must be quick, and may fail."""
        self._exit_steps.append(step)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.received is not None:
            self._exit_now(signum)
        self.received = signum
        if self._immediate > 0:
            raise Interrupted(signum)

    def _exit_now(self, signum: int) -> None:
        if not self._exiting.acquire(blocking=False):
            return  # the watcher or the handler is exiting already
        for step in reversed(self._exit_steps):
            try:
                step(signum)
            except BaseException:  # noqa: BLE001 - nothing may keep the process from exiting now
                pass
        try:
            if sys.stderr.isatty():
                sys.stderr.write("\x1b[?25h")  # the progress bar hid the cursor
            sys.stderr.write(
                f"\nstopped at once by a second {signal_name(signum)}: every frame written so far is on disk; "
                "the survey's end (final fruit table, recording footer) was not written\n"
            )
            sys.stdout.flush()
            sys.stderr.flush()
        except BaseException:  # noqa: BLE001
            pass
        os._exit(128 + signum)
