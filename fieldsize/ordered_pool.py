"""Measure several frames at once, in threads, and hand the results on in frame order.

OpenCV, numpy and onnxruntime release the GIL in their heavy calls, so two frames measured at once use
two cores. Each worker thread has its own copy of the work (`make_worker`: its own plugins, which are
not required to be thread-safe), at most `window` frames are in flight (memory stays bounded), and the
results come out in the order the frames went in, so the tracker and the sinks see the survey exactly
as they would one frame at a time.

When the consumer stops early (an interrupt, an error), `close()` waits for the frames in flight and
returns their results, so a survey can still write what it measured.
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
        self.failed: BaseException | None = None  # the exception of the item whose failure ended `map`

    def _run(self, item: Item) -> Result:
        work = getattr(self._local, "work", None)
        if work is None:
            work = self._local.work = self._make_worker()
        return work(item)

    def map(self, items: Iterable[Item]) -> Iterator[Result]:
        """The results of `items` in their order. An item's exception is raised when its turn comes; the
        items after it that were already started are left for `close()`."""
        source = iter(items)
        exhausted = False
        while True:
            while not exhausted and len(self._pending) < self._window:
                try:
                    item = next(source)
                except StopIteration:
                    exhausted = True
                    break
                self._pending.append(self._executor.submit(self._run, item))
            if not self._pending:
                return
            future = self._pending[0]
            try:
                result = future.result()
            except BaseException:
                if future.done():  # the item's own failure: it is consumed; an interrupt leaves it for close()
                    self._pending.popleft()
                    self.failed = future.exception()
                raise
            self._pending.popleft()
            yield result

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
