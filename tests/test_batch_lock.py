"""One batch per output folder: a second `fieldsize survey` batch into a folder another batch is writing
(its batch.json among it) is refused, naming the holder, and the first one's outputs stay intact."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import REPO, assert_one_line_error
from fieldsize.cli.app import app
from fieldsize.run_lock import LOCK_NAME, RunLock

runner = CliRunner()
FIELDSIZE = Path(sys.executable).with_name("fieldsize")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def two_rows(lab_recording, tmp_path) -> Path:
    rows = tmp_path / "rows"
    rows.mkdir()
    for name in ("a", "b"):
        shutil.copy(lab_recording, rows / f"{name}.db3")
    return rows


def test_a_batch_into_a_folder_another_batch_holds_is_refused_naming_it(two_rows, tmp_path):
    out = tmp_path / "batch"
    out.mkdir()
    (out / "batch.json").write_text('{"runs": []}')
    lock = RunLock(out, "batch")
    lock.acquire(print)
    try:
        result = invoke("survey", two_rows, "--out", out, "--jobs", "1", "--no-rerun", "-q")
        assert_one_line_error(result, "in use by another batch", f"PID {os.getpid()}")
    finally:
        lock.release()
    assert (out / "batch.json").read_text() == '{"runs": []}'  # untouched
    assert sorted(p.name for p in out.iterdir()) == ["batch.json"]  # no run folder, and the lock is gone


@pytest.mark.slow
def test_a_lock_left_by_a_dead_batch_is_taken_over_with_a_warning(two_rows, tmp_path):
    out = tmp_path / "batch"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    record = {"pid": int(dead.stdout), "host": socket.gethostname(), "started": "2026-01-01T00:00:00Z", "what": "batch"}
    (out / LOCK_NAME).write_text(json.dumps(record))
    result = invoke("survey", two_rows, "--out", out, "--jobs", "1", "--no-rerun", "-q")
    assert result.exit_code == 0, result.output
    assert f"took over the lock of {out}, left by a batch that is no longer running" in result.output
    assert not (out / LOCK_NAME).exists()


@pytest.mark.slow
def test_two_batches_at_once_into_one_folder_one_refuses_and_the_other_is_intact(two_rows, tmp_path):
    out = tmp_path / "batch"
    first = subprocess.Popen([str(FIELDSIZE), "survey", str(two_rows), "--out", str(out), "--jobs", "1", "--no-rerun",
                              "-q"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while not (out / LOCK_NAME).exists():
            assert first.poll() is None, first.communicate()
            time.sleep(0.02)
        second = invoke("survey", two_rows, "--out", out, "--jobs", "1", "--no-rerun", "-q")
        _, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err
    assert_one_line_error(second, "in use by another batch", f"PID {first.pid}")
    batch = json.loads((out / "batch.json").read_text())
    assert batch["status"] == "complete" and [r["status"] for r in batch["runs"]] == ["complete", "complete"]
    for name in ("a", "b"):
        manifest = json.loads((out / name / "manifest.json").read_text())
        assert manifest["status"] == "complete" and manifest["frames"] == 6
    assert not (out / LOCK_NAME).exists()
