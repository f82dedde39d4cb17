"""`fieldsize review`: the summary read back through Rerun's reader equals the CSVs; the viewer is started
on the recording with the review blueprint, natively with a display or as a web viewer on 127.0.0.1."""

from __future__ import annotations

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest
import rerun.blueprint as rrb
from typer.testing import CliRunner

from fieldsize.cli.app import app
from fieldsize.errors import SourceError
from fieldsize.review import open_run, review_blueprint, summarize, viewer_binary
from fieldsize.review import viewer as viewer_module
from fieldsize.sinks import read_frame, read_rrd_summary

runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fieldsize.survey import survey
    from fieldsize.synth import generate

    folder = tmp_path_factory.mktemp("review")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        rec = generate("row", folder / "row.db3", frames=40, seed=0)
        survey(str(rec.recording), "tomato-d435", folder / "run")
    return folder / "run"


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _stats(cells: list[str]) -> tuple[float, float]:
    v = np.array([float(c) for c in cells if c != ""])
    return float(v.mean()), float(v.std(ddof=1))


@pytest.mark.slow
def test_summary_numbers_from_the_recording_equal_the_csvs(run_dir: Path) -> None:
    summary = summarize(open_run(run_dir))
    lines = {line.name: line for line in summary.lines}
    assert all(line.recording is not None and line.csv is not None for line in summary.lines)
    assert summary.disagreements == [] and summary.finalized

    detections, fruits = _csv_rows(run_dir / "detections.csv"), _csv_rows(run_dir / "fruits.csv")
    sized = [f for f in fruits if f["sized"] == "1"]
    assert len(fruits) >= 2 and len(detections) > 40
    assert lines["frames"].recording == 40
    assert lines["detections"].recording == len(detections)
    assert lines["track ids"].recording == len({r["track_id"] for r in detections if int(r["track_id"]) >= 0})
    assert lines["fruit"].recording == len(fruits)
    assert lines["fruit sized"].recording == len(sized)
    for prefix, rows in (("detection", detections), ("fruit", sized)):
        for key in ("height", "width"):
            mean, sd = _stats([r[f"{key}_mm"] for r in rows])
            assert lines[f"{prefix} {key} mean"].recording == pytest.approx(mean, abs=0.01)
            assert lines[f"{prefix} {key} SD"].recording == pytest.approx(sd, abs=0.01)


@pytest.mark.slow
def test_the_recording_maps_each_fruit_in_the_row_frame(run_dir: Path) -> None:
    fruits = read_rrd_summary(run_dir / "recording.rrd")["fruits"]
    rows = _csv_rows(run_dir / "fruits.csv")
    assert fruits is not None and len(fruits["fruit_id"]) == len(rows)
    for axis in "xyz":
        assert fruits[f"row_{axis}_mm"] == pytest.approx([float(r[f"row_{axis}_mm"]) for r in rows], abs=0.006)
    xs = [float(r["row_x_mm"]) for r in rows]
    assert max(xs) - min(xs) > 200  # 40 frames at 0.3-0.5 m/s: the fruit spread along the row


@pytest.mark.slow
def test_recording_carries_track_ids_per_box_and_in_labels(run_dir: Path) -> None:
    detections = _csv_rows(run_dir / "detections.csv")
    logged = read_rrd_summary(run_dir / "recording.rrd")["per_detection"]["track_id"]
    assert logged == [int(r["track_id"]) for r in detections]
    frame = next(int(r["frame"]) for r in detections if int(r["track_id"]) >= 0)
    expected = [f"#{r['track_id']} " for r in detections if int(r["frame"]) == frame and int(r["track_id"]) >= 0]
    labels = read_frame(run_dir / "recording.rrd", frame).labels
    assert [label[: len(prefix)] for label, prefix in zip(labels, expected)] == expected


@pytest.mark.slow
def test_summary_marks_a_disagreement_and_exits_2(run_dir: Path, tmp_path: Path) -> None:
    changed = tmp_path / "run"
    shutil.copytree(run_dir, changed)
    lines = (changed / "fruits.csv").read_text().splitlines()
    (changed / "fruits.csv").write_text("\n".join(lines[:-1]) + "\n")  # one fruit fewer than the recording
    result = runner.invoke(app, ["review", str(changed), "--summary"])
    assert result.exit_code == 2, result.output
    fruit_line = next(line for line in result.output.splitlines() if line.startswith("fruit "))
    fruits_in_recording = len(lines) - 1  # the header
    assert fruit_line.split() == ["fruit", str(fruits_in_recording), str(fruits_in_recording - 1), "DISAGREE"]
    assert "disagree on: fruit" in result.output


@pytest.mark.slow
def test_summary_json(run_dir: Path) -> None:
    result = runner.invoke(app, ["review", str(run_dir), "--summary", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["disagreements"] == [] and data["finalized"] is True
    assert data["numbers"]["frames"] == {"recording": 40.0, "csv": 40.0, "unit": "", "agrees": True}
    assert data["numbers"]["fruit"]["recording"] == len(_csv_rows(run_dir / "fruits.csv"))


@pytest.mark.slow
def test_no_display_says_so_and_suggests_web_or_summary(run_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = runner.invoke(app, ["review", str(run_dir)])
    assert result.exit_code == 1
    assert "no display" in result.output and "--web" in result.output and "--summary" in result.output


@pytest.mark.slow
def test_native_viewer_gets_the_recording_and_the_saved_blueprint(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    calls: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viewer_module, "run_viewer", lambda argv, env: calls.append(argv) or 0)
    result = runner.invoke(app, ["review", str(run / "recording.rrd")])
    assert result.exit_code == 0, result.output
    assert calls == [[str(viewer_binary()), str(run / "recording.rrd"), str(run / "review.rbl")]]
    assert os.access(calls[0][0], os.X_OK) and (run / "review.rbl").stat().st_size > 1000


def test_blueprint_lays_out_colour_depth_3d_and_size_plots() -> None:
    views = []
    pending = [review_blueprint().root_container]
    while pending:
        part = pending.pop()
        if isinstance(part, rrb.Container):
            pending.extend(part.contents)
        else:
            assert isinstance(part, rrb.View)
            views.append((type(part).__name__, str(part.origin), part.contents))
    by_kind = sorted(kind for kind, _, _ in views)
    assert by_kind == ["Spatial2DView", "Spatial2DView", "Spatial3DView", "Spatial3DView", "TimeSeriesView",
                       "TimeSeriesView"]
    assert sorted(origin for kind, origin, _ in views if kind == "Spatial3DView") == ["/row", "/world"]
    contents = " ".join(str(c) for _, _, c in views)
    for entity in ("image/color", "image/detections", "image/depth", "sizes/height_mm", "sizes/width_mm"):
        assert entity in contents


def test_missing_run_and_missing_recording(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="run folder not found"):
        open_run(tmp_path / "nothing")
    with pytest.raises(SourceError, match="no recording.rrd"):
        open_run(tmp_path)


def _viewer_starts() -> str | None:
    try:
        done = subprocess.run([str(viewer_binary()), "--version"], check=False, capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"the Rerun viewer binary cannot start here: {exc}"
    return None if done.returncode == 0 else f"the Rerun viewer binary exits {done.returncode} here"


@pytest.mark.slow
def test_web_viewer_serves_on_loopback_and_stops(run_dir: Path, tmp_path: Path) -> None:
    reason = _viewer_starts()
    if reason:
        pytest.skip(reason)
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    env = {**os.environ, "BROWSER": "true"}  # never open a browser from a test
    proc = subprocess.Popen(
        [sys.executable, "-c", "from fieldsize.cli.app import main; main()", "review", str(run), "--web", "--seconds", "6"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert "serving the Rerun web viewer at http://127.0.0.1:" in first, first
        address = first.split(" at ", 1)[1].strip()
        assert urlparse(address).hostname == "127.0.0.1"
        with urllib.request.urlopen(address, timeout=10) as response:
            assert response.status == 200
        assert proc.wait(timeout=30) == 0  # --seconds ends the server by itself
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert (run / "review.rbl").is_file()


@pytest.mark.slow
def test_web_refuses_a_port_in_use(run_dir: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = runner.invoke(app, ["review", str(run_dir), "--web", "--port", str(port), "--seconds", "1"])
    assert result.exit_code == 1
    assert f"port {port} on 127.0.0.1 is in use" in result.output and "serving" not in result.output


def test_a_survey_that_found_no_fruit_logs_an_empty_fruit_table(tmp_path: Path, monkeypatch) -> None:
    from fieldsize.sinks import RerunSink

    monkeypatch.setenv("HOME", str(tmp_path))
    with RerunSink(tmp_path / "none.rrd") as sink:
        sink.log_fruits([])
    fruits = read_rrd_summary(tmp_path / "none.rrd")["fruits"]
    assert fruits is not None and fruits["fruit_id"] == [] and fruits["sized"] == []
    with RerunSink(tmp_path / "untracked.rrd"):
        pass
    assert read_rrd_summary(tmp_path / "untracked.rrd")["fruits"] is None  # no tracker: no table at all
