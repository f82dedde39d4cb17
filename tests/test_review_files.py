"""`review` names a missing or corrupt file as such and exits non-zero (never "agree" on a run it could not
check); the viewer it starts stops with it, has Rerun's telemetry off, and serves on 127.0.0.1 only."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fieldsize.cli.app import app
from fieldsize.review import viewer as viewer_module

runner = CliRunner()


@pytest.fixture(scope="module")
def lab_run(lab_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fieldsize.survey import survey

    folder = tmp_path_factory.mktemp("review-files")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        survey(str(lab_recording), "tomato-d435", folder / "run")
    return folder / "run"


def _copy(run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy


def _summary(run: Path) -> tuple[int, list[str]]:
    result = runner.invoke(app, ["review", str(run), "--summary"])
    assert "Traceback" not in result.output
    return result.exit_code, result.output.splitlines()


def test_a_complete_run_agrees(lab_run: Path) -> None:
    code, lines = _summary(lab_run)
    assert code == 0 and lines[-1] == "recording and CSVs agree"
    assert not any(line.startswith("problem:") for line in lines)


@pytest.mark.parametrize(
    ("name", "damage", "says"),
    [
        ("detections.csv", None, "problem: detections.csv is missing"),
        ("detections.csv", b"frame,x\n1,\0\0\n", "problem: detections.csv is corrupt"),
        ("detections.csv", b"\xff\xfe\x00garbage\n", "problem: detections.csv is corrupt"),
        ("manifest.json", None, "problem: manifest.json is missing"),
        ("manifest.json", b'{"status": "complete", ', "problem: manifest.json is corrupt: not valid JSON"),
        ("manifest.json", b"[1, 2, 3]", "problem: manifest.json is corrupt: not a fieldsize manifest"),
        ("fruits.csv", None, "problem: fruits.csv is missing"),
        ("fruits.csv", b"secret,words\n1,2\n", "problem: fruits.csv is corrupt"),
    ],
)
def test_a_missing_or_corrupt_file_is_named_and_the_run_not_called_agreeing(
    lab_run: Path, tmp_path: Path, name: str, damage: bytes | None, says: str
) -> None:
    run = _copy(lab_run, tmp_path)
    if damage is None:
        (run / name).unlink()
    else:
        (run / name).write_bytes(damage)
    code, lines = _summary(run)
    assert code == 1, lines
    problems = [line for line in lines if line.startswith("problem:")]
    assert len(problems) == 1 and problems[0].startswith(says), lines
    assert "secret" not in "\n".join(lines)  # a file's content is never echoed
    assert lines[-1].startswith("the run cannot be checked") and "agree" not in lines[-1]

    as_json = runner.invoke(app, ["review", str(run), "--summary", "--json"])
    assert as_json.exit_code == 1 and json.loads(as_json.output)["problems"] == [problems[0][len("problem: "):]]


def test_every_missing_file_is_named_on_its_own_line(lab_run: Path, tmp_path: Path) -> None:
    run = _copy(lab_run, tmp_path)
    (run / "manifest.json").unlink()
    (run / "detections.csv").write_bytes(b"\0\0\0")
    code, lines = _summary(run)
    problems = [line for line in lines if line.startswith("problem:")]
    assert code == 1 and len(problems) == 2
    assert any("manifest.json is missing" in p for p in problems) and any("detections.csv is corrupt" in p for p in problems)


# ---------------------------------------------------------------- the viewer stops with fieldsize

FAKE_VIEWER = textwrap.dedent("""
    import os, socket, sys, time
    args = sys.argv[1:]
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((args[args.index("--bind") + 1], int(args[args.index("--web-viewer-port") + 1])))
    s.listen()
    config = os.path.join(os.environ["XDG_CONFIG_HOME"], "rerun", "analytics.json")
    with open(os.environ["FAKE_VIEWER_REPORT"] + ".tmp", "w") as f:
        f.write(str(os.getpid()) + "\\n" + open(config).read())
    os.replace(os.environ["FAKE_VIEWER_REPORT"] + ".tmp", os.environ["FAKE_VIEWER_REPORT"])
    while True:
        time.sleep(1)
""")
# fieldsize review --web with the viewer binary swapped for FAKE_VIEWER (the real one is heavy)
REVIEW_WITH_FAKE_VIEWER = textwrap.dedent("""
    import sys
    from pathlib import Path
    import fieldsize.review.viewer as viewer
    fake = Path(sys.argv[1])
    viewer.viewer_binary = lambda: fake
    from fieldsize.cli.app import main
    sys.argv = ["fieldsize", *sys.argv[2:]]
    main()
""")


def _gone(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] in ("Z", "X")


def _wait_for(condition, what: str, limit_s: float = 60.0) -> None:
    deadline = time.monotonic() + limit_s  # a bound on waiting for an event, not a timing assertion
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"{what} did not happen")
        time.sleep(0.05)


@pytest.fixture
def fake_viewer(tmp_path: Path) -> Path:
    path = tmp_path / "rerun"
    path.write_text(f"#!{sys.executable}\n{FAKE_VIEWER}")
    path.chmod(0o755)
    return path


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to see the viewer process")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_the_viewer_stops_with_review(lab_run: Path, tmp_path: Path, fake_viewer: Path, signum: int) -> None:
    run = _copy(lab_run, tmp_path)
    report = tmp_path / "viewer.txt"
    viewer_pid = None
    proc = subprocess.Popen(
        [sys.executable, "-c", REVIEW_WITH_FAKE_VIEWER, str(fake_viewer), "review", str(run), "--web"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "FAKE_VIEWER_REPORT": str(report)},
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert "serving the Rerun web viewer at http://127.0.0.1:" in first, first + proc.stdout.read()
        _wait_for(report.exists, "the viewer's start")
        pid_line, config = report.read_text().split("\n", 1)
        viewer_pid = int(pid_line)
        assert json.loads(config)["analytics_enabled"] is False  # telemetry off in the viewer's own config
        assert not _gone(viewer_pid)
        proc.send_signal(signum)
        code = proc.wait(timeout=60)
        rest = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    try:
        _check_ended(code, rest, signum, viewer_pid)
    finally:
        if viewer_pid is not None and not _gone(viewer_pid):
            os.kill(viewer_pid, signal.SIGKILL)  # a failed test leaves no viewer behind


def _check_ended(code: int, rest: str, signum: int, viewer_pid: int) -> None:
    if signum == signal.SIGKILL:  # nothing of fieldsize ran: the kernel tells the viewer (PR_SET_PDEATHSIG)
        assert code == -signal.SIGKILL
    else:
        assert code == 0 and f"stopped ({signal.Signals(signum).name})" in rest, rest
    _wait_for(lambda: _gone(viewer_pid), "the viewer's end")


def test_the_native_viewer_gets_the_run_and_an_environment_without_telemetry(
    lab_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = _copy(lab_run, tmp_path)
    calls: list[tuple[list[str], dict]] = []

    def run_viewer(command: list[str], env: dict[str, str]) -> int:
        config = Path(env["XDG_CONFIG_HOME"]) / "rerun" / "analytics.json"
        calls.append((command, json.loads(config.read_text())))
        return 0

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viewer_module, "run_viewer", run_viewer)
    result = runner.invoke(app, ["review", str(run)])
    assert result.exit_code == 0, result.output
    [(command, analytics)] = calls
    assert command == [str(viewer_module.viewer_binary()), str(run / "recording.rrd"), str(run / "review.rbl")]
    assert analytics["analytics_enabled"] is False


def test_the_web_viewer_is_bound_to_loopback_only() -> None:
    command = viewer_module.web_command(Path("r.rrd"), Path("r.rbl"), 9090, 9876)
    assert command[command.index("--bind") + 1] == "127.0.0.1"


def test_the_real_viewer_reads_its_analytics_off() -> None:
    try:
        binary = viewer_module.viewer_binary()
    except viewer_module.ViewerError as exc:
        pytest.skip(str(exc))
    with viewer_module.viewer_environment() as env:
        try:
            done = subprocess.run([str(binary), "analytics", "config"], env=env, capture_output=True, text=True,
                                  timeout=60, stdin=subprocess.DEVNULL)
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"the Rerun viewer binary cannot run here: {exc}")
        folder = Path(env["XDG_CONFIG_HOME"])
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["analytics_enabled"] is False
        assert "failed to load analytics config" not in done.stderr
        assert folder.is_dir() and folder != Path.home() / ".config"
    assert not folder.exists()  # the private config folder is removed


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="needs POSIX signal masks")
def test_a_stop_signal_during_the_announcement_acts_once_it_is_whole(lab_run: Path, tmp_path: Path, fake_viewer: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    # A SIGTERM that arrives while the address is printed used to raise inside the console's print and leave
    # it buffering every later line: `review --web` then exited 0 without saying it stopped.
    run = _copy(lab_run, tmp_path)
    monkeypatch.setattr(viewer_module, "viewer_binary", lambda: fake_viewer)
    monkeypatch.setenv("FAKE_VIEWER_REPORT", str(tmp_path / "viewer.txt"))
    said: list[str] = []

    def announce(url: str) -> None:
        said.append("address")
        os.kill(os.getpid(), signal.SIGTERM)
        said.append("how to stop")

    with pytest.raises(viewer_module.Stopped), viewer_module.stop_on_signals():
        viewer_module.serve_web(run / "recording.rrd", tmp_path / "blueprint.rbl", on_ready=announce)
    assert said == ["address", "how to stop"]
