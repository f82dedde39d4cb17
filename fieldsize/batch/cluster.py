"""The batch's surveys on an existing Dask scheduler (`--cluster tcp://host:8786`): one task per recording.

Each worker needs fieldsize installed (the same version) and must reach the inputs and --out at the same
paths (a shared file system). The profile travels inside the task. A task whose worker is lost is run again
on another by the scheduler (and `RETRIES` more times after an error); the run folder it left unfinished is
replaced, since its manifest does not say complete. Dask is an optional extra: `pip install fieldsize[cluster]`."""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from typing import Any

from fieldsize.batch.task import SurveyTask, run_task
from fieldsize.errors import ConfigError, SourceError

SCHEDULER_VARIABLE = "FIELDSIZE_DASK_SCHEDULER"
RETRIES = 1  # an exception out of a task (never a survey's own failure: that is its result) is retried once
INSTALL_HINT = "--cluster needs Dask: pip install 'fieldsize[cluster]' (or pip install 'dask[distributed]')"
CONNECT_TIMEOUT_S = 20


def scheduler_address(given: str | None) -> str | None:
    return given or os.environ.get(SCHEDULER_VARIABLE) or None


def require_dask() -> None:
    """ConfigError saying how to install Dask, when it is not installed (checked before anything is planned)."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise ConfigError(INSTALL_HINT) from None


def _client(address: str) -> Any:
    require_dask()
    from dask.distributed import Client

    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise SourceError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def survey_on_worker(task: SurveyTask) -> dict[str, Any]:
    """The task as a Dask worker runs it (the function must be importable there: fieldsize installed)."""
    return run_task(task)


def run_on_cluster(
    address: str, tasks: list[SurveyTask], on_result: Callable[[SurveyTask, dict[str, Any]], None],
    on_submitted: Callable[[int], None] | None = None,
) -> bool:
    """Submit every task and hand each result to `on_result` as it ends. Returns False when interrupted
    (Ctrl-C): the tasks not finished are cancelled and given the result `interrupted`; a survey already
    running on a worker may still finish there (its folder then says so, and the next batch skips it)."""
    from dask.distributed import as_completed

    client = _client(address)
    batch = uuid.uuid4().hex[:8]
    by_key: dict[str, SurveyTask] = {}
    futures = []
    try:
        for task in tasks:
            key = f"fieldsize-survey-{task.name}-{batch}"
            by_key[key] = task
            futures.append(client.submit(survey_on_worker, task, key=key, pure=False, retries=RETRIES))
        if on_submitted is not None:
            on_submitted(len(futures))
        ended: set[str] = set()
        try:
            for future in as_completed(futures):
                ended.add(future.key)
                on_result(by_key[future.key], _result_of(future))
        except KeyboardInterrupt:
            left = [f for f in futures if f.key not in ended]
            client.cancel(left)
            for future in left:
                on_result(by_key[future.key], {
                    "status": "interrupted",
                    "error": "interrupted (Ctrl-C): cancelled on the cluster; a survey already running there may "
                             "still finish, its run folder says how it ended",
                })
            return False
        return True
    finally:
        client.close()


def _result_of(future: Any) -> dict[str, Any]:
    if future.status == "error":
        exc = future.exception()
        return {"status": "failed", "error": f"the task failed on the cluster: {type(exc).__name__}: {exc}"}
    if future.status == "cancelled":
        return {"status": "interrupted", "error": "cancelled on the cluster"}
    return future.result()
