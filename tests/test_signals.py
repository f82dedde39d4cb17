"""SIGINT, SIGTERM and SIGHUP stop a survey cleanly (fieldsize.signals), and every sink ends at the same
frame whatever stops it (fieldsize.pipeline.write_frame)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import REPO
from fieldsize.errors import SinkError
from fieldsize.pipeline import FrameWriteError, write_frame
from fieldsize.signals import Interrupted, SurveySignals
from fieldsize.sinks.csv_sink import CsvSink, read_detections_csv
from fieldsize.sinks.manifest import ManifestWriter
from test_sinks import make_result

FIELDSIZE = Path(sys.executable).with_name("fieldsize")


# ---------------------------------------------------------------- the handlers, in this process


def test_a_signal_during_a_frame_is_raised_at_the_next_frame_boundary():
    with pytest.raises(Interrupted) as caught:
        with SurveySignals() as signals:
            os.kill(os.getpid(), signal.SIGTERM)  # a frame in flight: noted, not raised
            finished_the_frame = True
            with signals.interruptible():  # waiting for the next frame
                pytest.fail("the noted signal should have been raised on entering")
    assert finished_the_frame
    assert (caught.value.status, caught.value.exit_code) == ("interrupted (SIGTERM)", 143)


def _hangup_default() -> None:
    """A child's SIGHUP back to its default: the tests may run under nohup (CI started by a script), and an
    ignored SIGHUP rightly stays ignored in a survey."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


@pytest.fixture
def hangup_default():
    previous = signal.signal(signal.SIGHUP, signal.SIG_DFL)
    yield
    signal.signal(signal.SIGHUP, previous)


def test_a_signal_while_waiting_for_a_frame_is_raised_at_once(hangup_default):
    with SurveySignals() as signals:
        with pytest.raises(Interrupted) as caught:
            with signals.interruptible():
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(30)  # a source that waits for ever
        assert caught.value.status == "interrupted (SIGHUP)" and caught.value.exit_code == 129
        signals.received = None  # this test's end is not an interrupted survey's


def test_a_signal_during_the_end_is_raised_once_the_end_is_done():
    ended = []
    with pytest.raises(Interrupted, match="SIGINT"):
        with SurveySignals():
            os.kill(os.getpid(), signal.SIGINT)
            ended.append(True)
    assert ended == [True]


def test_handlers_are_restored_and_nohup_is_respected():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a job started with `&` by a script
    try:
        with SurveySignals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, signal.SIG_DFL)  # kill -INT works
            assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_IGN, signal.SIG_DFL)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == before[signal.SIGTERM]
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def test_a_second_signal_exits_at_once_after_the_cheap_steps(tmp_path):
    script = f"""
        import os, signal, sys, threading, time
        from fieldsize.signals import SurveySignals
        threading.Thread(target=time.sleep, args=(60,)).start()  # a thread the shutdown would wait for
        with SurveySignals() as signals:
            signals.on_exit_now(lambda signum: open({str(tmp_path / "step")!r}, "w").write(str(signum)))
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(60)
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=50,
                          preexec_fn=_hangup_default)
    assert proc.returncode == 143
    assert (tmp_path / "step").read_text() == str(int(signal.SIGTERM))
    err = proc.stderr.decode()
    assert "Traceback" not in err and "second SIGTERM" in err


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="blocks in glibc's pthread_mutex_lock")
def test_a_second_signal_exits_even_while_the_main_thread_is_stuck_in_c_code(tmp_path):
    """Stuck in a C call that no signal interrupts (as librealsense stopping a playback can be), the main
    thread runs no Python handler: the watcher of the wakeup fd exits all the same."""
    script = """
        import ctypes, os, signal, threading
        from fieldsize.signals import SurveySignals
        libc = ctypes.CDLL("libc.so.6")
        mutex = ctypes.create_string_buffer(64)  # all zero: PTHREAD_MUTEX_INITIALIZER
        with SurveySignals():
            os.kill(os.getpid(), signal.SIGTERM)  # the first: noted
            threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGHUP)).start()
            libc.pthread_mutex_lock(mutex)
            libc.pthread_mutex_lock(mutex)  # a second lock of a normal mutex: waits for ever, in C
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=60,
                          preexec_fn=_hangup_default)
    assert proc.returncode == 128 + signal.SIGHUP, proc.stderr.decode()[-2000:]
    assert "stopped at once by a second SIGHUP" in proc.stderr.decode()


# ---------------------------------------------------------------- sinks in lockstep


class FailingSink:
    """A sink that cannot give a frame back (like the recording) and fails on frame `at`."""

    def __init__(self, at: int) -> None:
        self.at, self.frames = at, 0

    def write(self, result) -> None:
        if result.frame.index == self.at:
            raise SinkError("cannot write out/recording.rrd: File too large")
        self.frames += 1

    def finish(self, end) -> None:
        pass


def _manifest(path: Path) -> ManifestWriter:
    return ManifestWriter(path, profile={}, plugins={}, input_path=None, rewrite_every=1)


def test_a_sink_failing_mid_frame_leaves_every_output_at_the_frame_before(tmp_path):
    csv_sink, recording, manifest = CsvSink(tmp_path / "d.csv"), FailingSink(at=3), _manifest(tmp_path / "m.json")
    sinks = [csv_sink, recording, manifest]
    for i in range(3):
        write_frame(sinks, make_result(i, 2))
    with pytest.raises(FrameWriteError, match="File too large, at frame 3") as caught:
        write_frame(sinks, make_result(3, 2))
    assert caught.value.kept is False
    csv_sink.close()
    rows = read_detections_csv(tmp_path / "d.csv")
    assert sorted({r["frame"] for r in rows}) == [0, 1, 2] and len(rows) == 6
    assert recording.frames == 3 and (manifest.data["frames"], manifest.data["detections"]) == (3, 6)


def test_the_manifest_failing_after_the_recording_keeps_counting_the_frame(tmp_path):
    csv_sink, recording, manifest = CsvSink(tmp_path / "d.csv"), FailingSink(at=-1), _manifest(tmp_path / "m.json")
    write_frame([csv_sink, recording, manifest], make_result(0, 1))
    (tmp_path / "m.json").unlink()
    (tmp_path / "m.json").mkdir()  # the manifest can no longer be replaced
    with pytest.raises(FrameWriteError, match="at frame 1") as caught:
        write_frame([csv_sink, recording, manifest], make_result(1, 2))
    assert caught.value.kept is True  # the recording holds frame 1: so do the CSV and the manifest's count
    csv_sink.close()
    assert len(read_detections_csv(tmp_path / "d.csv")) == 3 and recording.frames == 2
    assert (manifest.data["frames"], manifest.data["detections"]) == (2, 3)


def test_without_a_recording_a_failing_manifest_takes_the_frame_back_from_every_sink(tmp_path):
    csv_sink, manifest = CsvSink(tmp_path / "d.csv"), _manifest(tmp_path / "m.json")
    write_frame([csv_sink, manifest], make_result(0, 1))
    (tmp_path / "m.json").unlink()
    (tmp_path / "m.json").mkdir()
    with pytest.raises(FrameWriteError) as caught:
        write_frame([csv_sink, manifest], make_result(1, 2))
    assert caught.value.kept is False
    csv_sink.close()
    assert len(read_detections_csv(tmp_path / "d.csv")) == 1 and manifest.data["frames"] == 1


# ---------------------------------------------------------------- a real `fieldsize survey`, signalled


@pytest.fixture(scope="module")
def long_row(small_row_120: Path) -> Path:
    return small_row_120


def _frames_in_csv(csv: Path) -> set[int]:
    try:
        lines = csv.read_text().splitlines()[1:]
    except OSError:
        return set()
    return {int(line.split(",", 1)[0]) for line in lines if line}


def _ignored_interrupt() -> None:
    _hangup_default()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_survey(recording: Path, out: Path) -> subprocess.Popen:
    """`fieldsize survey` in a process of its own, started with SIGINT ignored (as a job started with `&`
    by a script is), once it has written two frames with detections."""
    proc = subprocess.Popen(
        [str(FIELDSIZE), "survey", str(recording), "--out", str(out), "-q"], cwd=REPO,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        preexec_fn=_ignored_interrupt,
    )
    while len(_frames_in_csv(out / "detections.csv")) < 2:
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read().decode()[-3000:] if proc.stderr else "the survey ended")
        time.sleep(0.05)
    assert proc.poll() is None, "the survey ended before the signal: use a longer recording"
    return proc


def _stop(proc: subprocess.Popen, *signums: int) -> str:
    try:
        for signum in signums:
            proc.send_signal(signum)
        return proc.communicate(timeout=300)[1].decode()
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP", "SIGINT"])
def test_a_signalled_survey_ends_like_an_interrupted_one(long_row, tmp_path, name):
    """Signalled once some frames are written, the survey writes its end: exit 128 + the signal, one line,
    the status naming the signal, and every output at the same frame. SIGINT stops it although it
    started with SIGINT ignored."""
    signum = getattr(signal, name)
    out = tmp_path / "run"
    proc = _start_survey(long_row, out)
    err = _stop(proc, signum)
    assert proc.returncode == 128 + signum, err[-3000:]
    assert [line for line in err.splitlines() if line.strip()] == [
        f"interrupted by {name}: everything measured so far has been written"
    ]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == f"interrupted ({name})"
    rows = read_detections_csv(out / "detections.csv")
    frames = manifest["frames"]
    assert 2 <= frames < 120 and manifest["stats"]["frames"] == frames
    assert manifest["detections"] == len(rows) and max(r["frame"] for r in rows) < frames

    from fieldsize.sinks.rrd_read import read_rrd_summary

    recording = read_rrd_summary(out / "recording.rrd")
    assert recording["finalized"] is True and recording["frames"] == frames
    assert sum(recording["detections_per_frame"]) == len(rows)
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv", "fruits.csv", "manifest.json", "recording.rrd"]
    review = subprocess.run([str(FIELDSIZE), "review", str(out), "--summary"], capture_output=True, cwd=REPO)
    assert review.returncode == 0, review.stdout.decode()[-3000:] + review.stderr.decode()[-2000:]


@pytest.mark.slow
def test_a_second_signal_stops_a_survey_at_once(long_row, tmp_path):
    """Two different signals at once (the same one twice may arrive as one): the second exits at once,
    with its code, the manifest saying so, no traceback, and no lock or temporary file left."""
    out = tmp_path / "run"
    proc = _start_survey(long_row, out)
    err = _stop(proc, signal.SIGTERM, signal.SIGHUP)
    status = json.loads((out / "manifest.json").read_text())["status"]
    found = re.match(r"interrupted \((SIG\w+)\), then stopped at once by a second (SIG\w+) ", status)
    assert found is not None and {found[1], found[2]} == {"SIGTERM", "SIGHUP"}, status
    second = found[2]
    assert proc.returncode == 128 + getattr(signal, second), err[-3000:]
    assert "Traceback" not in err and f"stopped at once by a second {second}" in err
    assert read_detections_csv(out / "detections.csv")  # whole rows, every frame written so far
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv", "fruits.csv", "manifest.json", "recording.rrd"]


# ---------------------------------------------------------------- after kill -9: how far behind


def test_the_manifest_is_rewritten_a_second_after_the_last_time_even_between_rewrite_frames(tmp_path, monkeypatch):
    from fieldsize.sinks import manifest as manifest_module

    now = [100.0]
    monkeypatch.setattr(manifest_module.time, "monotonic", lambda: now[0])
    path = tmp_path / "m.json"
    writer = ManifestWriter(path, profile={}, plugins={}, input_path=None, rewrite_every=30)
    on_disk = []
    for i in range(10):  # a slow survey: 5 frames a second
        now[0] += 0.2
        writer.write(make_result(i, 1))
        on_disk.append(json.loads(path.read_text())["frames"])
    assert on_disk == [0, 0, 0, 0, 5, 5, 5, 5, 5, 10]  # never more than a second of frames behind


def test_a_slow_survey_gets_a_fruit_table_every_second(monkeypatch):
    from fieldsize import fruit_stage
    from fieldsize.fruit_stage import FruitStage
    from fieldsize.fusion_options import FusionOptions
    from test_tracking import SpyTracker, frame_result

    now = [0.0]
    monkeypatch.setattr(fruit_stage.time, "perf_counter", lambda: now[0])
    stage = FruitStage(SpyTracker(), FusionOptions(rewrite_every=30, min_sightings=1))
    tables = []
    for k in range(40):
        now[0] += 0.25  # 4 frames a second: 30 frames would be 7.5 s
        if stage.track(frame_result(k, [], [])).fruits is not None:
            tables.append(k + 1)
    assert tables == [5, 9, 13, 17, 21, 25, 29, 33, 37]  # a second after the first frame, then every second


# ---------------------------------------------------------------- a survey whose recording fails mid-run


@pytest.mark.slow
def test_a_write_failure_in_the_recording_leaves_every_output_at_the_frame_before(lab_recording, tmp_path, monkeypatch):
    """The recording cannot take frame 3 (a full disk): detections.csv and the manifest end at frame 2 too,
    and the error names frame 3."""
    from fieldsize import survey as survey_module
    from fieldsize.sinks.rerun_sink import RerunSink

    class FullAtFrame3(RerunSink):
        def write(self, result):
            if result.frame.index == 3:
                raise SinkError(f"cannot write {self.path}: No space left on device")
            super().write(result)

    monkeypatch.setattr(survey_module, "RerunSink", FullAtFrame3)
    out = tmp_path / "run"
    with pytest.raises(SinkError, match=r"No space left on device, at frame 3 \(3 frames measured before it"):
        survey_module.survey(str(lab_recording), "tomato-d435", out)
    rows = read_detections_csv(out / "detections.csv")
    manifest = json.loads((out / "manifest.json").read_text())
    assert max(r["frame"] for r in rows) == 2 and manifest["frames"] == 3 and manifest["detections"] == len(rows)
    assert manifest["status"].startswith("failed: cannot write") and manifest["stats"]["frames"] == 3

    from fieldsize.sinks.rrd_read import read_rrd_summary

    assert read_rrd_summary(out / "recording.rrd")["frames"] == 3
