"""One survey of a batch as a picklable task: what a worker process (--jobs) or a Dask worker (--cluster) runs.

The task carries the profile's text, resolved and validated by the parent before anything was started, so
a worker surveys with exactly the profile the batch was planned with, whether or not it can read the file."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldsize.errors import FieldsizeError

Report = Callable[[tuple[Any, ...]], None]
FRAME_REPORT_S = 0.25  # at most this often a worker reports its frame count


@dataclass(frozen=True)
class ProfileSpec:
    """A profile as loaded by the parent: its file's path and text, and the --set overrides."""

    path: str
    text: str
    overrides: tuple[str, ...] = ()

    def local_file(self) -> str:
        """A path to this profile on this machine: its own file when it reads the same here, else a copy in
        a temporary folder (under the same file name, so the profile's default name is unchanged)."""
        own = Path(self.path)
        try:
            if own.read_text(encoding="utf-8") == self.text:
                return self.path
        except OSError:
            pass
        folder = Path(tempfile.mkdtemp(prefix="fieldsize-profile-"))
        copy = folder / own.name
        copy.write_text(self.text, encoding="utf-8")
        return str(copy)


@dataclass(frozen=True)
class SurveyTask:
    name: str
    input: str
    folder: str
    profile: ProfileSpec
    max_frames: int | None = None
    rerun: bool | None = None
    redo: bool = False  # a complete run in the folder may be replaced (--redo)
    created: float = field(default_factory=time.time)


def _summary(folder: Path) -> dict[str, Any]:
    from fieldsize.batch.plan import read_manifest

    manifest = read_manifest(folder) or {}
    stats = manifest.get("stats") if isinstance(manifest.get("stats"), dict) else {}
    return {
        "manifest_status": manifest.get("status"),
        "sha256": (manifest.get("input") or {}).get("sha256"),
        "frames": manifest.get("frames"),
        "detections": manifest.get("detections"),
        "fruits": stats.get("fruits"),
        "started": manifest.get("start_time"),
        "ended": manifest.get("end_time"),
    }


def _made_by_this_task(folder: Path, task: SurveyTask) -> bool:
    """Whether the folder's complete run was made after the task was created: an earlier attempt of it
    (a Dask worker that finished the survey but was lost before it answered)."""
    from datetime import datetime

    started = _summary(folder).get("started")
    try:
        return isinstance(started, str) and datetime.fromisoformat(started).timestamp() >= task.created
    except ValueError:
        return False


def run_task(task: SurveyTask, report: Report | None = None) -> dict[str, Any]:
    """Survey `task.input` into `task.folder` with fieldsize.survey.survey(). Never raises for a domain
    error: the result says `failed` with the one-line message. KeyboardInterrupt gives `interrupted`."""
    from fieldsize.batch.plan import read_manifest
    from fieldsize.survey import survey

    folder = Path(task.folder)
    if (read_manifest(folder) or {}).get("status") == "complete" and not task.redo:
        if _made_by_this_task(folder, task):
            return {"status": "complete", "error": None, **_summary(folder)}
        return {"status": "refused", "error": f"{folder} holds a complete run: give --redo to replace it",
                **_summary(folder)}
    last = [0.0]

    def on_start(source: Any) -> None:
        if report is not None:
            from fieldsize.cli.progress import expected_frames

            report(("start", task.name, expected_frames(source.info, task.max_frames), os.getpid()))

    def on_frame(result: Any, stats: Any) -> None:
        now = time.monotonic()
        if report is not None and now - last[0] >= FRAME_REPORT_S:
            last[0] = now
            report(("frame", task.name, stats.frames, stats.fps, stats.detections))

    status, error = "complete", None
    warnings: list[str] = []
    try:
        stats, _ = survey(
            task.input, task.profile.local_file(), folder, on_frame=on_frame, on_start=on_start,
            max_frames=task.max_frames, rerun=task.rerun, on_warning=warnings.append,
            overrides=task.profile.overrides, overwrite=True,
        )
        if report is not None:
            report(("frame", task.name, stats.frames, stats.fps, stats.detections))
    except KeyboardInterrupt:
        status, error = "interrupted", _summary(folder).get("manifest_status") or "interrupted"
    except FieldsizeError as exc:
        status, error = "failed", " ".join(str(exc).split())
    except Exception as exc:  # a bug in a plugin must not take the other runs of the batch with it
        status, error = "failed", f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    return {"status": status, "error": error, "warnings": warnings, **_summary(folder)}
