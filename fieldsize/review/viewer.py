"""Start the Rerun viewer shipped in the rerun-sdk wheel on a run's recording and review blueprint: natively
(needs a display) or as a web viewer served on 127.0.0.1 only.

The viewer never outlives fieldsize: SIGTERM and SIGHUP stop fieldsize as Ctrl-C does (`stop_on_signals`),
which ends the viewer, and on Linux the viewer is also told by the kernel to stop when fieldsize dies
without a word (kill -9: PR_SET_PDEATHSIG). Its telemetry is off: Rerun 0.41 has no flag or environment
variable for that, only its analytics config file, so the viewer gets a private config folder
($XDG_CONFIG_HOME, removed afterwards) whose rerun/analytics.json says analytics are disabled; the user's
own Rerun settings are not touched.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any
from urllib.parse import quote

from fieldsize.errors import FieldsizeError

LOOPBACK = "127.0.0.1"
START_TIMEOUT_S = 20.0


PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class ViewerError(FieldsizeError):
    """The Rerun viewer cannot be found or started."""


class Stopped(KeyboardInterrupt):
    """fieldsize was told to stop (SIGTERM, SIGHUP) while the viewer ran: handled as Ctrl-C is."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise Stopped, so that the viewer is ended as at Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: FrameType | None) -> None:
        raise Stopped(signum)

    previous = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _die_with_parent(parent: int) -> Callable[[], None] | None:
    """A preexec_fn asking the kernel to send the child SIGTERM when its parent dies (Linux), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


@contextlib.contextmanager
def viewer_environment() -> Iterator[dict[str, str]]:
    """The viewer's environment: this one, with a private config folder in which Rerun's analytics are off."""
    with tempfile.TemporaryDirectory(prefix="fieldsize-viewer-config-") as tmp:
        config = Path(tmp) / "rerun"
        config.mkdir()
        (config / "analytics.json").write_text(json.dumps({
            "analytics_enabled": False,
            "analytics_id": "0",
            "metadata": {},
            "config_file_path": str(config / "analytics.json"),
            "data_dir_path": str(Path(tmp) / "analytics"),
        }), encoding="utf-8")
        yield {**os.environ, "XDG_CONFIG_HOME": tmp}


def start_viewer(command: list[str], env: dict[str, str], **popen: Any) -> subprocess.Popen[bytes]:
    """Start the viewer as a child that stops with fieldsize."""
    try:
        return subprocess.Popen(command, env=env, preexec_fn=_die_with_parent(os.getpid()), **popen)  # noqa: PLW1509
    except OSError as exc:
        raise ViewerError(f"cannot start the Rerun viewer: {exc.strerror or exc}") from None


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Within the block, Ctrl-C, SIGTERM and SIGHUP wait; one that came meanwhile acts as the block ends.
    An exception raised by a signal handler mid-way through a print can leave the console buffering every
    later line, the message saying the review stopped included."""
    blocked = set(STOP_SIGNALS) | {signal.SIGINT}
    mask = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, blocked) if mask else None
    try:
        yield
    finally:
        if previous is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def stop_viewer(proc: subprocess.Popen[bytes]) -> None:
    """End the viewer (SIGTERM, then SIGKILL after 5 s); a second signal meanwhile waits until it is done."""
    with signals_held():
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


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
    with viewer_environment() as env:
        return run_viewer(native_command(recording, blueprint), env)


def run_viewer(command: list[str], env: dict[str, str]) -> int:
    """Run the viewer until it exits; its exit code. It is stopped when this returns in any other way."""
    proc = start_viewer(command, env)
    try:
        return proc.wait()
    finally:
        stop_viewer(proc)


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
    with tempfile.TemporaryDirectory(prefix="fieldsize-review-") as tmp, viewer_environment() as env:
        log = Path(tmp) / "viewer.log"
        with open(log, "wb") as out:
            proc = start_viewer(web_command(recording, blueprint, web_port, grpc_port), env,
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            try:
                deadline = time.monotonic() + START_TIMEOUT_S
                while not _listening(web_port):
                    if proc.poll() is not None:
                        raise ViewerError(f"the Rerun web viewer stopped at start: {_last_line(log)}")
                    if time.monotonic() > deadline:
                        raise ViewerError(f"the Rerun web viewer did not answer on port {web_port} "
                                          f"within {START_TIMEOUT_S:.0f} s")
                    time.sleep(0.1)
                with signals_held():  # the address is announced whole, then a stop signal acts
                    on_ready(web_address(web_port, grpc_port))
                try:
                    proc.wait(timeout=seconds)
                except subprocess.TimeoutExpired:
                    pass
                if proc.returncode not in (None, 0):
                    raise ViewerError(f"the Rerun web viewer stopped: {_last_line(log)}")
            finally:
                stop_viewer(proc)
