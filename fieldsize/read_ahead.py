"""Reading runs ahead of measuring: a thread plays the input (decode, align, depth correction, the
registration check) up to a few frames ahead of the survey's loop, so that the two overlap where the
libraries release the GIL (pyrealsense2, OpenCV, onnxruntime and NumPy do).

Frames come out in order, and at most `depth` wait in memory. An error the reader meets is raised in the
consumer at the frame where it happened, after every frame before it. Signals stay with the main thread:
the reader never sees them, and leaving the `with` block (normally, on an error or on an interrupt) stops
the reader and waits for it, so that the source is closed only once nothing reads from it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from types import TracebackType
from typing import Generic, TypeVar

T = TypeVar("T")

DEPTH = 3  # frames read ahead: enough to absorb the reader's jitter, few enough to bound memory
_POLL_S = 0.1  # how often a blocked reader or consumer looks whether it should stop
_JOIN_S = 30.0  # how long leaving waits for the reader, which may sit in a library call

_FRAME, _END, _ERROR = "frame", "end", "error"


class ReadAhead(Generic[T]):
    """An iterator over `items`, read by a background thread at most `depth` items ahead."""

    def __init__(self, items: Iterable[T], depth: int = DEPTH) -> None:
        self._items = items
        self._queue: queue.Queue[tuple[str, object]] = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="fieldsize-read-ahead", daemon=True)
        self._done = False

    def __enter__(self) -> ReadAhead[T]:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop the reader and wait for it (it drops what it read ahead)."""
        self._stop.set()
        waited = 0.0
        while self._thread.is_alive() and waited < _JOIN_S:  # past that it is stuck in a library call: a daemon
            self._drain()
            self._thread.join(_POLL_S)
            waited += _POLL_S
        self._drain()

    def _drain(self) -> None:
        try:
            while True:
                self._queue.get_nowait()
        except queue.Empty:
            pass

    def _put(self, item: tuple[str, object]) -> bool:
        """Hand one item to the consumer; False once the reader is told to stop."""
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _read(self) -> None:
        iterator = iter(self._items)
        try:
            for item in iterator:
                if not self._put((_FRAME, item)):
                    return
            self._put((_END, None))
        except BaseException as exc:  # handed to the consumer, raised there at this point of the input
            self._put((_ERROR, exc))
        finally:
            close = getattr(iterator, "close", None)
            if close is not None:
                try:
                    close()  # a generator's own clean-up runs in the thread that ran it
                except Exception:  # noqa: BLE001 - the consumer has the reader's first error already
                    pass

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        while True:
            try:
                kind, value = self._queue.get(timeout=_POLL_S)  # a timeout, so that a signal is seen at once
                break
            except queue.Empty:
                if not self._thread.is_alive() and self._queue.empty():
                    self._done = True
                    raise StopIteration from None
        if kind == _FRAME:
            return value  # type: ignore[return-value]
        self._done = True
        if kind == _ERROR:
            assert isinstance(value, BaseException)
            raise value
        raise StopIteration

