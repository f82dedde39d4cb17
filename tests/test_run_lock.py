"""One survey per output folder (fieldsize.run_lock), and outputs never written through a symbolic link."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import assert_one_line_error
from fieldsize.cli.app import app
from fieldsize.errors import SinkError
from fieldsize.run_lock import LOCK_NAME, FolderInUseError, RunLock

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def held_lock(tmp_path):
    """Another process holding the lock of tmp_path/run until the test ends."""
    out = tmp_path / "run"
    out.mkdir()
    script = f"""
        import sys
        from pathlib import Path
        from fieldsize.run_lock import RunLock
        lock = RunLock(Path({str(out)!r}))
        lock.acquire(print)
        print("held", flush=True)
        sys.stdin.read()
        lock.release()
    """
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"held", proc.stderr.read().decode()
        yield out, proc.pid
    finally:
        proc.communicate(b"", timeout=60)
    assert not (out / LOCK_NAME).exists()  # its holder removed it on release


def test_a_second_survey_into_a_locked_folder_is_refused_naming_the_holder(lab_recording, held_lock):
    out, pid = held_lock
    assert_one_line_error(invoke("survey", lab_recording, "--out", out), f"PID {pid}", "in use by another survey")
    assert_one_line_error(invoke("survey", lab_recording, "--out", out, "--overwrite"), f"PID {pid}")
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def test_a_run_in_progress_is_not_replaced_by_overwrite(lab_recording, tmp_path):
    out = tmp_path / "run"
    assert invoke("survey", lab_recording, "--out", out, "-q").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    lock = RunLock(out)
    lock.acquire(print)  # as a survey into it would
    try:
        assert_one_line_error(invoke("survey", lab_recording, "--out", out, "--overwrite"), f"PID {os.getpid()}")
    finally:
        lock.release()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_lock_in_one_process_refuses_a_second_holder(tmp_path):
    first, second = RunLock(tmp_path), RunLock(tmp_path)
    first.acquire(print)
    try:
        with pytest.raises(FolderInUseError, match=f"PID {os.getpid()} on {socket.gethostname()}"):
            second.acquire(print)
    finally:
        first.release()
    second.acquire(print)  # free again
    second.release()
    assert list(tmp_path.iterdir()) == []


def test_a_lock_left_by_a_dead_process_is_taken_over_with_a_warning(lab_recording, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(gone.stdout)
    record = {"pid": dead_pid, "host": socket.gethostname(), "started": "2026-01-01T00:00:00.000+00:00"}
    (out / LOCK_NAME).write_text(json.dumps(record))
    result = invoke("survey", lab_recording, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.output.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "took over the lock" in warnings[0] and f"PID {dead_pid}" in warnings[0]
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert not (out / LOCK_NAME).exists()


def test_a_lock_of_a_live_process_without_flock_is_respected(tmp_path):
    """Where flock does nothing (some network file systems) the PID stands in for it: the parent of this
    test is alive on this host, so its lock is respected."""
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname(),
                                                 "started": "2026-01-01T00:00:00.000+00:00"}))
    with pytest.raises(FolderInUseError, match=f"PID {os.getppid()}"):
        RunLock(tmp_path).acquire(print)


@pytest.mark.parametrize("output", ["detections.csv", "recording.rrd", "manifest.json", "fruits.csv", LOCK_NAME])
def test_an_output_that_is_a_symbolic_link_is_refused_and_its_target_untouched(lab_recording, tmp_path, output):
    out = tmp_path / "run"
    out.mkdir()
    target = tmp_path / "elsewhere.txt"
    target.write_text("not the survey's\n")
    (out / output).symlink_to(target)
    result = invoke("survey", lab_recording, "--out", out, "--overwrite")
    assert_one_line_error(result, f"{out / output} is a symbolic link")
    assert target.read_text() == "not the survey's\n"
    assert sorted(p.name for p in out.iterdir()) == [output]


def test_a_dangling_link_is_not_followed_either(tmp_path):
    from fieldsize.sinks.csv_sink import CsvSink

    (tmp_path / "detections.csv").symlink_to(tmp_path / "created-elsewhere.csv")
    with pytest.raises(SinkError, match="is a symbolic link"):
        CsvSink(tmp_path / "detections.csv")
    assert not (tmp_path / "created-elsewhere.csv").exists()


def test_a_survey_leaves_no_lock_and_no_temporary_file(lab_recording, tmp_path):
    out = tmp_path / "run"
    assert invoke("survey", lab_recording, "--out", out, "-q").exit_code == 0
    (out / ".manifest.json.0badc0de.tmp").write_text("{")  # left by a killed run
    (out / ".fruits.csv.0badc0de.tmp").write_text("fruit_id")
    assert invoke("survey", lab_recording, "--out", out, "-q", "--overwrite").exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv", "fruits.csv", "manifest.json", "recording.rrd"]
