"""The batch's surveys in worker processes on this machine (`--jobs N`).

Workers are started with the "spawn" method (nothing of the parent's state, threads or open files is
inherited) in their own process group, so that a Ctrl-C on the terminal reaches the parent alone: the
parent stops starting surveys and passes the SIGINT on to each worker with a survey running, which ends
it as an interrupted survey ends (everything measured kept, its manifest saying `interrupted`). An idle
worker ignores SIGINT. Workers report their progress through a queue; the parent reads it in a thread."""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from fieldsize.batch.task import SurveyTask, run_task

_queue: Any = None  # the worker's progress queue and the batch's stop flag, set by _init_worker
_stop: Any = None
NOT_STARTED = {"status": "interrupted", "error": "not started: the batch was interrupted (Ctrl-C) before it"}


def _init_worker(queue: Any, stop: Any) -> None:
    global _queue, _stop
    _queue, _stop = queue, stop
    os.setpgrp()  # its own process group: a terminal's Ctrl-C goes to the parent, which passes it on
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _report(event: tuple[Any, ...]) -> None:
    try:
        _queue.put(event)
    except (OSError, ValueError):
        pass  # the parent is gone or stopped listening: the survey goes on, its files say how it went


def _run_in_worker(task: SurveyTask) -> dict[str, Any]:
    if _stop.is_set():  # queued before the Ctrl-C, taken after it
        return dict(NOT_STARTED)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # only while a survey runs
    try:
        return run_task(task, _report)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Batch:
    """The parent's side: which worker surveys what, and the Ctrl-C that stops the batch."""

    def __init__(self) -> None:
        self.running: dict[str, int] = {}  # task name -> pid of the worker surveying it
        self.interrupted = False
        self.futures: dict[Future[dict[str, Any]], SurveyTask] = {}
        self.stop: Any = None

    def on_sigint(self, signum: int, frame: Any) -> None:
        self.interrupted = True
        self.stop.set()
        for future in self.futures:
            future.cancel()  # those not handed to a worker yet
        for pid in list(self.running.values()):
            _interrupt(pid)

    def started(self, name: str, pid: int) -> None:
        self.running[name] = pid
        if self.interrupted:  # it began as the Ctrl-C came
            _interrupt(pid)


def run_local(
    tasks: list[SurveyTask], jobs: int, on_event: Callable[[tuple[Any, ...]], None],
    on_result: Callable[[SurveyTask, dict[str, Any]], None],
) -> bool:
    """Run every task, at most `jobs` at a time; `on_event` gets the workers' progress events, `on_result`
    each task's result as it ends. Returns False when interrupted (Ctrl-C): the surveys running then end as
    interrupted, those not started are given the result `interrupted` without running."""
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    batch = _Batch()
    batch.stop = context.Event()

    def listen() -> None:
        while (event := queue.get()) is not None:
            if event[0] == "start":
                batch.started(event[1], event[3])
            on_event(event)

    listener = threading.Thread(target=listen, name="fieldsize-batch-progress", daemon=True)
    listener.start()
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, batch.on_sigint) if in_main else None
    executor = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=context, initializer=_init_worker,
                                   initargs=(queue, batch.stop))
    try:
        batch.futures = {executor.submit(_run_in_worker, task): task for task in tasks}
        pending = set(batch.futures)
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in done:
                task = batch.futures[future]
                batch.running.pop(task.name, None)
                on_result(task, _result_of(future))
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        if in_main:
            signal.signal(signal.SIGINT, previous)
        queue.put(None)
        listener.join(timeout=5)
        queue.close()
    return not batch.interrupted


def _interrupt(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGINT)
    except ProcessLookupError:
        pass  # it ended meanwhile


def _result_of(future: Future[dict[str, Any]]) -> dict[str, Any]:
    if future.cancelled():
        return dict(NOT_STARTED)
    exc = future.exception()
    if exc is not None:  # the worker process itself died (out of memory, killed)
        return {"status": "failed", "error": f"the worker process died: {type(exc).__name__}: {exc}"}
    return future.result()
