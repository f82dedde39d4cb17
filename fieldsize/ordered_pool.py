"""Measure several frames at once, in threads, and hand the results on in frame order.

OpenCV, numpy and onnxruntime release the GIL in their heavy calls, so two frames measured at once use
two cores. Each worker thread has its own copy of the work (`make_worker`: its own plugins, which are
not required to be thread-safe), at most `window` frames are in flight (memory stays bounded), and the
results come out in the order the frames went in, so the tracker and the sinks see the survey exactly
as they would one frame at a time.

When the consumer stops early (an interrupt, an error), `close()` waits for the frames in flight and
returns their results, so a survey can still write what it measured. Waiting for a result (`wait`, which
an interrupt may cut short) and taking it (`take`) are two calls, so that no interrupt falls between a
result leaving the pool and the consumer holding it.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Generic, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")


class OrderedPool(Generic[Item, Result]):
    def __init__(self, make_worker: Callable[[], Callable[[Item], Result]], workers: int, window: int) -> None:
        if workers < 1 or window < workers:
            raise ValueError(f"need workers >= 1 and window >= workers, got {workers} and {window}")
        self._make_worker = make_worker
        self._local = threading.local()
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fieldsize-measure")
        self._window = window
        self._pending: collections.deque[Future[Result]] = collections.deque()
        self._closed = False
        self._source: Iterator[Item] | None = None
        self.failed: BaseException | None = None  # the exception of the item whose failure ended `map`

    def _run(self, item: Item) -> Result:
        work = getattr(self._local, "work", None)
        if work is None:
            work = self._local.work = self._make_worker()
        return work(item)

    def feed(self, items: Iterable[Item]) -> None:
        """The items to work on, pulled as room opens in the window."""
        self._source = iter(items)

    def wait(self) -> bool:
        """Start items until the window is full, then wait until the next result in order is ready: False
        when no item is left. Nothing is taken here, so an interrupt raised while waiting (or just after)
        loses no result: `close()` still hands it back."""
        while self._source is not None and len(self._pending) < self._window:
            try:
                item = next(self._source)
            except StopIteration:
                self._source = None
                break
            self._pending.append(self._executor.submit(self._run, item))
        if not self._pending:
            return False
        self._pending[0].exception()  # blocks until the head is done, without taking it
        return True

    def take(self) -> Result:
        """The next result in order, once `wait()` said there is one. Its item's exception is raised here
        (and kept in `failed`); the items after it that were already started are left for `close()`."""
        future = self._pending.popleft()
        error = future.exception()
        if error is not None:
            self.failed = error
            raise error
        return future.result()

    def map(self, items: Iterable[Item]) -> Iterator[Result]:
        """The results of `items` in their order (`feed`, then `wait` and `take` in turn). A consumer that
        can be interrupted between two results calls those itself: a result this generator has taken is
        lost if an exception strikes before the caller holds it."""
        self.feed(items)
        while self.wait():
            yield self.take()

    def close(self) -> list[Result]:
        """Wait for the items in flight; their results in order (those that failed left out)."""
        if self._closed:
            return []
        self._closed = True
        done = []
        while self._pending:
            future = self._pending.popleft()
            if future.exception() is None:
                done.append(future.result())
        self._executor.shutdown(wait=True)
        return done

    def __enter__(self) -> OrderedPool[Item, Result]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
