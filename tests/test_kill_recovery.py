"""After kill -9 every output still parses: `review --summary` reads the recording without its footer (or cut
mid-message) and says the run was killed at frame N, and `fuse` rebuilds its fruit table from detections.csv."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO
from fieldsize.review.run_state import Problems, read_manifest, run_state
from fieldsize.sinks.csv_sink import read_detections_csv
from fieldsize.sinks.rrd_read import complete_length, read_rrd_summary

FIELDSIZE = Path(sys.executable).with_name("fieldsize")
# detections.csv rows the survey has written when it is killed: past frame 30 of 60, so that the recording
# (flushed every 30 frames) holds frames to compare
ROWS_BEFORE_KILL = 50


@pytest.fixture(scope="module")
def row_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fieldsize.synth import generate

    folder = tmp_path_factory.mktemp("row")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        return generate("row", folder / "row.db3", frames=60, seed=0).recording


def _rows(path: Path) -> int:
    try:
        return max(path.read_bytes().count(b"\n") - 1, 0)
    except OSError:
        return 0


@pytest.fixture(scope="module")
def killed_run(row_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A survey killed with SIGKILL once its detections.csv holds ROWS_BEFORE_KILL rows."""
    out = tmp_path_factory.mktemp("killed") / "run"
    proc = subprocess.Popen([str(FIELDSIZE), "survey", str(row_recording), "--out", str(out), "-q"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=REPO)
    try:
        while proc.poll() is None and _rows(out / "detections.csv") < ROWS_BEFORE_KILL:
            time.sleep(0.05)  # polling for rows, not timing anything
        assert proc.poll() is None, "the survey ended before it could be killed: " + proc.stderr.read().decode()[-2000:]
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return out


@pytest.mark.slow
def test_review_summary_of_a_killed_run_says_killed_at_its_last_frame(killed_run: Path) -> None:
    manifest = json.loads((killed_run / "manifest.json").read_text())
    assert manifest["status"] == "running"  # what a killed survey leaves behind
    assert run_state(killed_run, read_manifest(killed_run / "manifest.json", Problems())).ended == "killed"
    rows = read_detections_csv(killed_run / "detections.csv")
    recording = read_rrd_summary(killed_run / "recording.rrd")
    assert recording["finalized"] is False
    last = max([r["frame"] for r in rows] + recording["frame_indices"])

    review = subprocess.run([str(FIELDSIZE), "review", str(killed_run), "--summary"], capture_output=True, text=True)
    assert review.returncode == 0, review.stdout + review.stderr
    assert f"run: killed at frame {last} " in review.stdout
    assert "recording and CSVs agree" in review.stdout and "DISAGREE" not in review.stdout
    assert "compared up to frame " in review.stdout
    assert "Traceback" not in review.stderr

    as_json = subprocess.run([str(FIELDSIZE), "review", str(killed_run), "--summary", "--json"], capture_output=True,
                             text=True)
    assert as_json.returncode == 0, as_json.stdout + as_json.stderr
    summary = json.loads(as_json.stdout)
    assert summary["ended"] == "killed" and summary["last_frame"] == last and summary["problems"] == []
    compared = summary["compared_up_to_frame"]
    assert summary["numbers"]["detections"]["csv"] == sum(r["frame"] <= compared for r in rows)


@pytest.mark.slow
def test_a_recording_cut_mid_message_is_read_up_to_the_cut(killed_run: Path, tmp_path: Path) -> None:
    whole = (killed_run / "recording.rrd").read_bytes()
    assert complete_length(killed_run / "recording.rrd") == len(whole)
    cut = tmp_path / "recording.rrd"
    # a kill in the middle of writing a message: its header promises more than the file holds
    cut.write_bytes(whole + struct.pack("<QQ", 2, 1 << 20) + b"x" * 100)
    summary = read_rrd_summary(cut)
    full = read_rrd_summary(killed_run / "recording.rrd")
    assert summary["cut_bytes"] == 116 and full["cut_bytes"] == 0
    assert summary["frame_indices"] == full["frame_indices"] and summary["frames"] > 0
    assert summary["per_detection"] == full["per_detection"]
    assert cut.stat().st_size == len(whole) + 116  # the file read is never changed


def test_a_file_that_is_no_recording_is_not_salvaged(tmp_path: Path) -> None:
    from fieldsize.errors import SourceError

    path = tmp_path / "recording.rrd"
    path.write_bytes(b"not a recording at all")
    assert complete_length(path) is None
    with pytest.raises(SourceError, match="cannot read recording"):
        read_rrd_summary(path)


@pytest.mark.slow
def test_fuse_rebuilds_the_fruit_table_of_a_killed_run(killed_run: Path, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(killed_run, run)
    before = (run / "fruits.csv").read_bytes()
    refused = subprocess.run([str(FIELDSIZE), "fuse", str(run)], capture_output=True, text=True)
    assert refused.returncode == 1 and "--overwrite" in refused.stderr and "Traceback" not in refused.stderr
    assert (run / "fruits.csv").read_bytes() == before  # never replaced without being asked

    done = subprocess.run([str(FIELDSIZE), "fuse", str(run), "--overwrite"], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "the run was killed" in done.stdout
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["fruit_table"].startswith("rebuilt from detections.csv at ")
    from fieldsize.sinks.fruits_csv import read_fruits_csv

    fruits = read_fruits_csv(run / "fruits.csv")
    assert manifest["stats"]["fruits"] == len(fruits) and manifest["stats"]["fruits_sized"] == sum(f.sized for f in fruits)
    assert manifest["fruit_table_rebuild"]["detections"] == len(read_detections_csv(run / "detections.csv"))
    review = subprocess.run([str(FIELDSIZE), "review", str(run), "--summary"], capture_output=True, text=True)
    assert review.returncode == 0 and "rebuilt from detections.csv" in review.stdout
