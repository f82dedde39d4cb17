"""`fieldsize bench signals`: SIGINT, SIGTERM and SIGHUP at seeded random moments of surveys run as child
processes; every one must leave outputs that `review --summary` accepts (issue 12 runs 10; this test 3)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from fieldsize.bench.signals import SIGNALS, Reference, last_frame, markdown, plan, run_signals


@pytest.fixture(scope="module")
def short_row(small_row_120: Path) -> Path:
    return small_row_120


def test_the_plan_sends_each_signal_in_turn_at_seeded_frames_of_the_survey():
    ref = Reference(first_frame_s=2.0, end_s=10.0, frames=600)
    ten = plan(10, 0, ref)
    assert ten == plan(10, 0, ref) and ten != plan(10, 1, ref)
    names = [name for name, _ in ten]
    assert set(names[:3]) == set(SIGNALS) and names[3:6] == names[:3]  # in turn
    assert all(0 <= frame < 599 for _, frame in ten) and len({frame for _, frame in ten}) >= 8


def test_the_last_frame_written_is_read_from_the_last_complete_row(tmp_path):
    assert last_frame(tmp_path) == -1  # no detections.csv yet
    (tmp_path / "detections.csv").write_bytes(b"frame,timestamp_s\n")
    assert last_frame(tmp_path) == -1
    (tmp_path / "detections.csv").write_bytes(b"frame,timestamp_s\n0,0.0\n7,0.2\n8,0.")  # frame 8 being written
    assert last_frame(tmp_path) == 7


@pytest.mark.slow
def test_three_signals_at_random_moments_each_leave_outputs_review_accepts(short_row, tmp_path):
    ref, trials = run_signals(str(short_row), "tomato-d435", 3, seed=0, keep=tmp_path / "runs")
    assert ref.frames == 120 and 0 < ref.first_frame_s < ref.end_s
    assert sorted(t.signal for t in trials) == sorted(SIGNALS)
    for t in trials:
        assert t.review_code == 0, t
        assert 0 <= t.at_frame < 119 and (t.delivered or t.status == "complete"), t
        if t.status != "complete":  # a signal at the last frames may come while the survey's end is written
            assert t.exit_code == 128 + getattr(signal, t.signal), t
            assert t.status == f"interrupted ({t.signal})", t
            assert t.frames is not None and 0 < t.frames < 120, t
    report = markdown(ref, trials, str(short_row), "tomato-d435", 0, "fieldsize bench signals --trials 3")
    assert "**3 of 3** trials left outputs on which `review --summary` exits 0" in report
