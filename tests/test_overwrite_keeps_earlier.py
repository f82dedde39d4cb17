"""`survey --overwrite` loses nothing: the earlier run is set aside until the new run commits its first
frame (fieldsize.earlier_run), and put back as it was when the new run ends without one, however it ends."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import REPO, assert_one_line_error
from fieldsize.cli.app import app
from fieldsize.earlier_run import ASIDE_PREFIX, EarlierRun
from fieldsize.errors import SourceError

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def finished_run(lab_recording, tmp_path_factory) -> Path:
    """A run folder holding a finished run (recording and a review layout included) and a file of the user's."""
    out = tmp_path_factory.mktemp("earlier") / "run"
    result = invoke("survey", lab_recording, "--out", out, "-q", "--max-frames", "2")
    assert result.exit_code == 0, result.output
    (out / "review.rbl").write_bytes(b"the earlier run's layout")
    (out / "notes.txt").write_text("my notes")
    return out


@pytest.fixture
def earlier(finished_run, tmp_path) -> tuple[Path, dict[str, bytes]]:
    """A copy of the finished run to replace, and what it holds."""
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    snapshot = _snapshot(out)
    assert {"manifest.json", "detections.csv", "fruits.csv", "recording.rrd"} <= set(snapshot)
    return out, snapshot


def _fail_at_first_frame(monkeypatch) -> None:
    from fieldsize import pipeline

    def measure(self, frame, timings):
        raise SourceError("frame 0 cannot be read")

    monkeypatch.setattr(pipeline.Measuring, "measure", measure)


def test_a_failure_before_the_first_frame_restores_the_earlier_run_intact(earlier, lab_recording, monkeypatch):
    out, before = earlier
    _fail_at_first_frame(monkeypatch)
    result = invoke("survey", lab_recording, "--out", out, "-q", "--overwrite")
    assert_one_line_error(result, "frame 0 cannot be read", f"the earlier run in {out} is kept as it was")
    assert _snapshot(out) == before  # every file back, byte for byte, and nothing of the failed run
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # no hidden folder, no lock


def test_a_run_that_finds_no_frame_restores_the_earlier_run(earlier, lab_recording, monkeypatch):
    out, before = earlier
    import fieldsize.survey as survey_module

    monkeypatch.setattr(survey_module, "corrected_frames", lambda source, correction: iter(()))
    result = invoke("survey", lab_recording, "--out", out, "-q", "--overwrite")
    assert_one_line_error(result, "holds no frames", "is kept as it was")
    assert _snapshot(out) == before


def test_a_successful_run_leaves_no_trace_of_the_earlier_one(earlier, lab_recording):
    out, before = earlier
    result = invoke("survey", lab_recording, "--out", out, "-q", "--overwrite", "--no-rerun")
    assert result.exit_code == 0, result.output
    assert f"replaced the earlier run in {out}" in result.output  # said, in one line
    names = sorted(p.name for p in out.iterdir())
    assert names == ["detections.csv", "fruits.csv", "manifest.json", "notes.txt"]  # no recording, no layout
    after = _snapshot(out)
    assert after["notes.txt"] == before["notes.txt"]
    assert after["detections.csv"] != before["detections.csv"]  # 6 frames now, not 2


def test_a_failure_after_the_first_frame_keeps_the_new_frames_and_removes_the_earlier_run(
        earlier, lab_recording, monkeypatch):
    out, _ = earlier
    from fieldsize import pipeline

    real = pipeline.Measuring.measure

    def measure(self, frame, timings):
        if frame.index >= 3:
            raise SourceError(f"frame {frame.index} cannot be read")
        return real(self, frame, timings)

    monkeypatch.setattr(pipeline.Measuring, "measure", measure)
    result = invoke("survey", lab_recording, "--out", out, "-q", "--overwrite", "--no-rerun")
    assert result.exit_code == 1
    assert "3 frames measured before it are in" in result.output
    assert not list(out.glob(ASIDE_PREFIX + "*")) and not (out / "recording.rrd").exists()


def test_a_signal_during_start_up_restores_the_earlier_run(earlier, lab_recording, monkeypatch):
    """SIGTERM while the input is hashed (start-up, before any frame): exit 143, the earlier run back."""
    out, before = earlier
    import fieldsize.survey as survey_module

    def describe_input(spec):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("the signal should have been raised at once while the input is hashed")

    monkeypatch.setattr(survey_module, "describe_input", describe_input)
    result = invoke("survey", lab_recording, "--out", out, "-q", "--overwrite")
    assert result.exit_code == 143, result.output
    assert f"the earlier run in {out} is kept as it was" in result.output
    assert _snapshot(out) == before


@pytest.mark.slow
def test_a_second_signal_during_start_up_exits_at_once_and_restores_the_earlier_run(earlier, lab_recording):
    """The exit at once skips every `finally`: the earlier run comes back among its cheap steps."""
    out, before = earlier
    script = f"""
        import os, signal, sys
        sys.argv = ["fieldsize", "survey", {str(lab_recording)!r}, "--out", {str(out)!r}, "-q", "--overwrite"]
        from fieldsize.sinks import manifest
        real_update = manifest.ManifestWriter.update

        def update(self, **fields):
            real_update(self, **fields)
            if os.path.exists(self.path):  # the new manifest is on disk, no frame yet: stopped at once
                os.kill(os.getpid(), signal.SIGTERM)
                os.kill(os.getpid(), signal.SIGHUP)

        manifest.ManifestWriter.update = update
        from fieldsize.cli.app import app
        app()
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120,
                          cwd=REPO, preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    err = proc.stderr.decode()
    assert proc.returncode == 129 and "stopped at once by a second SIGHUP" in err, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert _snapshot(out) == before


def test_an_earlier_run_left_aside_by_a_killed_survey_is_named_and_kept(earlier, lab_recording):
    out, before = earlier
    aside = EarlierRun.set_aside(out)  # as a survey killed with kill -9 before its first frame leaves it
    assert aside is not None and aside.folder.is_dir()
    result = invoke("survey", lab_recording, "--out", out, "-q", "--no-rerun", "--max-frames", "1")
    assert result.exit_code == 0, result.output
    assert f"{aside.folder} holds the files of an earlier run" in result.output
    assert _snapshot(aside.folder) == {k: v for k, v in before.items() if k != "notes.txt"}
