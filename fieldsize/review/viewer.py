"""Start the Rerun viewer shipped in the rerun-sdk wheel on a run's recording and review blueprint: natively
(needs a display) or as a web viewer served on 127.0.0.1 only."""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

from fieldsize.errors import FieldsizeError

LOOPBACK = "127.0.0.1"
START_TIMEOUT_S = 20.0


class ViewerError(FieldsizeError):
    """The Rerun viewer cannot be found or started."""


def viewer_binary() -> Path:
    """The `rerun` executable from the rerun-sdk wheel (rerun_cli/rerun), else one on PATH."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        for folder in spec.submodule_search_locations:
            for name in ("rerun", "rerun.exe"):
                candidate = Path(folder) / name
                if candidate.is_file() and os.access(candidate, os.X_OK):
                    return candidate
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("the Rerun viewer binary was not found (is rerun-sdk installed?)")
    return Path(found)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def native_command(recording: Path, blueprint: Path) -> list[str]:
    return [str(viewer_binary()), str(recording), str(blueprint)]


def open_native(recording: Path, blueprint: Path) -> int:
    """Run the native viewer until its window is closed; its exit code."""
    try:
        return subprocess.call(native_command(recording, blueprint))
    except OSError as exc:
        raise ViewerError(f"cannot start the Rerun viewer: {exc.strerror or exc}") from None


def free_port(port: int = 0) -> int:
    """`port` (0: any free one) once it is free on 127.0.0.1, so that only the viewer can answer on it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the viewer's server does: TIME_WAIT is free
        try:
            s.bind((LOOPBACK, port))
        except OSError as exc:
            reason = exc.strerror or exc
            raise ViewerError(f"port {port} on {LOOPBACK} is in use ({reason}): pick another --port") from None
        return int(s.getsockname()[1])


def web_command(recording: Path, blueprint: Path, web_port: int, grpc_port: int) -> list[str]:
    return [
        str(viewer_binary()), "--web-viewer", "--bind", LOOPBACK, "--web-viewer-port", str(web_port),
        "--port", str(grpc_port), "--hide-welcome-screen", str(recording), str(blueprint),
    ]


def web_address(web_port: int, grpc_port: int) -> str:
    return f"http://{LOOPBACK}:{web_port}/?url={quote(f'rerun+http://{LOOPBACK}:{grpc_port}/proxy', safe='')}"


def _listening(port: int) -> bool:
    try:
        with socket.create_connection((LOOPBACK, port), timeout=0.5):
            return True
    except OSError:
        return False


def _last_line(log: Path) -> str:
    lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1] if lines else "no output"


def serve_web(
    recording: Path,
    blueprint: Path,
    port: int | None = None,
    seconds: float | None = None,
    on_ready: Callable[[str], None] = print,
) -> None:
    """Serve the web viewer on 127.0.0.1 until `seconds` have passed (None: until Ctrl-C), then stop it.

    `on_ready` gets the address once the server answers. The viewer's own output goes to a temporary log,
    whose last line is the error when it cannot start (a port in use).
    """
    web_port, grpc_port = free_port(port or 0), free_port()
    with tempfile.TemporaryDirectory(prefix="fieldsize-review-") as tmp:
        log = Path(tmp) / "viewer.log"
        with open(log, "wb") as out:
            try:
                proc = subprocess.Popen(web_command(recording, blueprint, web_port, grpc_port),
                                        stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            except OSError as exc:
                raise ViewerError(f"cannot start the Rerun viewer: {exc.strerror or exc}") from None
            try:
                deadline = time.monotonic() + START_TIMEOUT_S
                while not _listening(web_port):
                    if proc.poll() is not None:
                        raise ViewerError(f"the Rerun web viewer stopped at start: {_last_line(log)}")
                    if time.monotonic() > deadline:
                        raise ViewerError(f"the Rerun web viewer did not answer on port {web_port} "
                                          f"within {START_TIMEOUT_S:.0f} s")
                    time.sleep(0.1)
                on_ready(web_address(web_port, grpc_port))
                try:
                    proc.wait(timeout=seconds)
                except subprocess.TimeoutExpired:
                    pass
                if proc.returncode not in (None, 0):
                    raise ViewerError(f"the Rerun web viewer stopped: {_last_line(log)}")
            finally:
                if proc.poll() is None:
                    proc.terminate()
                    try:
                        proc.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
