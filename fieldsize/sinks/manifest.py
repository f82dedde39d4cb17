"""DIR/manifest.json: how a run was made (profile, plugins, input, software) and how it ended.

Written when the run starts (status `running`), every `rewrite_every` frames and at the end, each
time atomically (a temporary file, fsync, os.replace), so the file is always complete JSON that
describes at least the run's start. Status: running, complete, interrupted, or `failed: <message>`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

import fieldsize
from fieldsize.errors import FieldsizeError, SinkError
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
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass  # the directory itself is unwritable; the error below says so
        raise SinkError(f"cannot write {path}: {exc.strerror or exc}") from None


class ManifestWriter:
    """A sink: counts frames and detections, rewrites the manifest every `rewrite_every` frames."""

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
    ) -> None:
        self.path = Path(path)
        self.rewrite_every = max(1, int(rewrite_every))
        self.finished = False
        self.data: dict[str, Any] = {
            "status": "running",
            "start_time": utc_now(),
            "end_time": None,
            "updated_time": None,
            "frames": 0,
            "detections": 0,
            "input": describe_input(input_path),
            "source": jsonable(source_info or {}),
            "profile_path": profile_path,
            "profile": jsonable(profile),
            "plugins": jsonable(plugins),
            "software": software_versions(),
            "stats": None,
        }
        self.save()

    def write(self, result: FrameResult) -> None:
        self.data["frames"] += 1
        self.data["detections"] += len(result)
        if self.data["frames"] % self.rewrite_every == 0:
            self.save()

    def update(self, **fields: Any) -> None:
        """Add or replace top-level fields (e.g. outputs), written with the next save."""
        self.data.update(jsonable(fields))

    def save(self) -> None:
        self.data["updated_time"] = utc_now()
        write_json_atomically(self.path, self.data)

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
            status = "interrupted"
        elif isinstance(exc, FieldsizeError):
            status = f"failed: {exc}"
        else:
            status = f"failed: {type(exc).__name__}: {exc}"
        try:
            self.end(status)
        except SinkError:
            pass  # the exception already propagating says more about the failure than this one would
