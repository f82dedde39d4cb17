"""DIR/manifest.json: how a run was made (profile, plugins, input, software) and how it ended.

Written when the run starts (status `running`), every `rewrite_every` frames or `rewrite_after_s`
seconds, whichever comes first (so that after kill -9 it lags the outputs by at most a second of
frames), and at the end, each time atomically (a temporary file of its own, fsync, os.replace), so the
file is always complete JSON that describes at least the run's start. Status: running, complete,
interrupted (`interrupted (SIGTERM)` when a signal stopped it: fieldsize.signals), or `failed: <message>`.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

import fieldsize
from fieldsize.errors import FieldsizeError, SinkError
from fieldsize.signals import interrupt_status
from fieldsize.sinks.output_files import refuse_link, replace_atomically
from fieldsize.types import FrameResult

if TYPE_CHECKING:
    from fieldsize.survey_end import SurveyEnd

HASH_CHUNK_BYTES = 1 << 20
# reported name -> distributions that may provide it (first one installed wins)
DISTRIBUTIONS = {
    "numpy": ("numpy",),
    "opencv": (
        "opencv-contrib-python-headless",
        "opencv-python-headless",
        "opencv-contrib-python",
        "opencv-python",
    ),
    "pyrealsense2": ("pyrealsense2", "pyrealsense2-macosx"),
    "rerun": ("rerun-sdk",),
    "onnxruntime": ("onnxruntime", "onnxruntime-gpu"),
}


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def software_versions() -> dict[str, str | None]:
    """Versions from package metadata, so nothing heavy (or $HOME-writing) is imported."""
    found: dict[str, str | None] = {
        "fieldsize": fieldsize.__version__,
        "python": platform.python_version(),
    }
    for name, dists in DISTRIBUTIONS.items():
        found[name] = None
        for dist in dists:
            try:
                found[name] = version(dist)
                break
            except PackageNotFoundError:
                continue
    found["platform"] = platform.platform()
    return found


def _hash_file(path: Path, digest: Any) -> int:
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(HASH_CHUNK_BYTES):
            digest.update(chunk)
            size += len(chunk)
    return size


def describe_input(input_path: str | Path | None) -> dict[str, Any]:
    """Path, kind, size and sha256 of the input. A folder's hash covers its files' relative names and
    contents in sorted order; an input that is not a path (a live camera) is recorded as given."""
    if input_path is None:
        return {"path": None}
    path = Path(input_path)
    info: dict[str, Any] = {"path": str(input_path)}
    try:
        if path.is_file():
            digest = hashlib.sha256()
            info.update(kind="file", size_bytes=_hash_file(path, digest), sha256=digest.hexdigest())
        elif path.is_dir():
            digest = hashlib.sha256()
            files = sorted(p for p in path.rglob("*") if p.is_file())
            total = 0
            for p in files:
                name = p.relative_to(path).as_posix().encode("utf-8")
                digest.update(len(name).to_bytes(8, "little") + name + p.stat().st_size.to_bytes(8, "little"))
                total += _hash_file(p, digest)
            info.update(kind="folder", files=len(files), size_bytes=total, sha256=digest.hexdigest())
        else:
            info.update(kind="other")
    except OSError as exc:
        info.update(kind="unreadable", error=exc.strerror or str(exc))
    return info


def jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays unpacked, NaN/inf as null, paths and the rest as text."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if hasattr(value, "to_dict"):
        return jsonable(value.to_dict())
    return str(value)


def write_json_atomically(path: Path, data: dict[str, Any]) -> None:
    """`data` as JSON in `path`, replaced whole (a temporary file of its own, fsync, rename)."""
    replace_atomically(path, (json.dumps(data, indent=2, allow_nan=False) + "\n").encode("utf-8"))


class ManifestWriter:
    """A sink: counts frames and detections, rewrites the manifest every `rewrite_every` frames or
    `rewrite_after_s` seconds, whichever comes first. `input_info` is describe_input's record of the input,
    when the caller has made it already."""

    def __init__(
        self,
        path: str | Path,
        *,
        profile: dict[str, Any],
        plugins: dict[str, Any],
        input_path: str | Path | None,
        source_info: dict[str, Any] | None = None,
        profile_path: str | None = None,
        rewrite_every: int = 30,
        rewrite_after_s: float = 1.0,
        input_info: dict[str, Any] | None = None,
    ) -> None:
        self.path = Path(path)
        self.rewrite_every = max(1, int(rewrite_every))
        self.rewrite_after_s = rewrite_after_s
        self.finished = False
        self._saved_at = time.monotonic()
        self._last_write: int | None = None  # detections of the last frame counted, until undone
        self.data: dict[str, Any] = {
            "status": "running",
            "start_time": utc_now(),
            "end_time": None,
            "updated_time": None,
            "frames": 0,
            "detections": 0,
            "input": input_info if input_info is not None else describe_input(input_path),
            "source": jsonable(source_info or {}),
            "profile_path": profile_path,
            "profile": jsonable(profile),
            "plugins": jsonable(plugins),
            "software": software_versions(),
            "stats": None,
        }
        refuse_link(self.path)
        self.save()

    def write(self, result: FrameResult) -> None:
        """Count the frame; rewrite the file when due. A failed rewrite raises SinkError with the frame
        counted (the survey's end writes it again, or says why it cannot)."""
        self.data["frames"] += 1
        self.data["detections"] += len(result)
        self._last_write = len(result)
        if self.data["frames"] % self.rewrite_every == 0 or time.monotonic() - self._saved_at >= self.rewrite_after_s:
            self.save()

    def undo_last_write(self) -> None:
        """Uncount the last frame written (another sink could not take it)."""
        detections = self._last_write
        if detections is not None:
            self.data["frames"] -= 1
            self.data["detections"] -= detections
            self._last_write = None

    def update(self, **fields: Any) -> None:
        """Add or replace top-level fields (e.g. outputs), written with the next save."""
        self.data.update(jsonable(fields))

    def save(self) -> None:
        self.data["updated_time"] = utc_now()
        write_json_atomically(self.path, self.data)
        self._saved_at = time.monotonic()

    def stopped_at_once(self, status: str) -> None:
        """Record a status while the process exits at once (a second signal), ending nothing else."""
        if not self.finished:
            self.data["status"] = " ".join(status.split())
            self.data["end_time"] = utc_now()
            self.save()

    def finish(self, end: SurveyEnd) -> None:
        """Record the survey's end: its status, end time and statistics. May be called again."""
        self.end(end.status, end.stats)

    def end(self, status: str, stats: dict[str, Any] | None = None) -> None:
        """Record the end: status (one line), end time and the run's statistics, if known."""
        self.data["status"] = " ".join(status.split())
        self.data["end_time"] = utc_now()
        if stats is not None:
            self.data["stats"] = jsonable(stats)
        self.finished = True
        self.save()

    def __enter__(self) -> ManifestWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.finished:
            return
        if exc is None:
            self.end("complete")
            return
        if isinstance(exc, KeyboardInterrupt):
            status = interrupt_status(exc)
        elif isinstance(exc, FieldsizeError):
            status = f"failed: {exc}"
        else:
            status = f"failed: {type(exc).__name__}: {exc}"
        try:
            self.end(status)
        except SinkError:
            pass  # the exception already propagating says more about the failure than this one would
