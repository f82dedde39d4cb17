"""pipeline.run with several measuring workers: the sinks get the same frames, in order, as with one;
an interrupt keeps what was in flight; a frame that fails ends the survey at the frame before it."""

from __future__ import annotations

import contextlib
import threading

import pytest

from conftest import make_frame
from fieldsize.pipeline import run
from fieldsize.types import DepthSamples, Detections, FrameResult, Measurements


class Chain:
    """A measuring chain that records which thread measured what, and fails on request."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.fail_at = fail_at
        self.thread = None

    def measure(self, frame, timings):
        if self.thread is None:
            self.thread = threading.get_ident()
        assert self.thread == threading.get_ident(), "a chain is used by one thread only"
        if frame.index == self.fail_at:
            raise RuntimeError(f"frame {frame.index} cannot be measured")
        timings["detect"] = 1.0
        return FrameResult(frame, Detections.empty(), DepthSamples.empty(), Measurements.empty(), timings)


class ListSink:
    def __init__(self) -> None:
        self.frames: list[int] = []

    def write(self, result):
        self.frames.append(result.frame.index)


def frames(n: int):
    base = make_frame()
    for k in range(n):
        yield make_frame(color=base.color, index=k)


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_the_sinks_get_every_frame_in_order_whatever_the_workers(workers):
    sink, chains = ListSink(), []

    def make():
        chains.append(Chain())
        return chains[-1]

    stats = run(frames(40), Chain(), [sink], workers=workers, make_measuring=make)
    assert sink.frames == list(range(40)) and stats.frames == 40
    assert (len(chains) == 0) if workers == 1 else (1 <= len(chains) <= workers)  # one chain per worker thread
    assert stats.stage_ms["detect"] == pytest.approx(40.0)


def test_max_frames_reads_no_more_than_asked():
    sink = ListSink()
    run(frames(40), Chain(), [sink], max_frames=7, workers=2, make_measuring=Chain)
    assert sink.frames == list(range(7))


class Stop(Exception):
    """What a signal raises in the interruptible wait."""


def interrupted_at(wait: int):
    entered = 0

    @contextlib.contextmanager
    def interruptible():
        nonlocal entered
        entered += 1
        if entered == wait:
            raise Stop
        yield

    return interruptible


def test_an_interrupt_keeps_the_frames_in_flight():
    sink = ListSink()
    with pytest.raises(Stop):
        run(frames(40), Chain(), [sink], workers=2, make_measuring=Chain, interruptible=interrupted_at(10))
    # nine frames handed on before the interrupt, then the ones already being measured: none lost, none skipped
    assert sink.frames == list(range(len(sink.frames))) and len(sink.frames) > 9


def interrupted_leaving(wait: int):
    """A signal that strikes as the wait is over, while still in the interruptible region: the result the
    wait was for is ready by then."""
    left = 0

    @contextlib.contextmanager
    def interruptible():
        nonlocal left
        yield
        left += 1
        if left == wait:
            raise Stop

    return interruptible


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("at", [1, 2, 5, 10])
def test_an_interrupt_as_a_wait_ends_loses_no_frame(workers, at):
    """A CI run once wrote frames 0, 1, 2 and 4 of a signalled survey: the result of frame 3 had left the
    pool when the signal struck. The frames written must be 0..n-1 whenever the signal comes."""
    sink = ListSink()
    with pytest.raises(Stop):
        run(frames(40), Chain(), [sink], workers=workers, make_measuring=Chain, interruptible=interrupted_leaving(at))
    assert sink.frames == list(range(len(sink.frames)))
    assert len(sink.frames) >= (at - 1 if workers == 1 else at)  # with workers, the frame waited for is kept


def test_a_frame_that_fails_ends_the_survey_at_the_frame_before_it():
    sink = ListSink()
    with pytest.raises(RuntimeError, match="frame 12"):
        run(frames(40), Chain(), [sink], workers=2, make_measuring=lambda: Chain(fail_at=12))
    assert sink.frames == list(range(12))


def test_one_worker_measures_on_the_calling_thread():
    chain = Chain()
    run(frames(5), chain, [ListSink()])
    assert chain.thread == threading.get_ident()


def test_an_error_while_committing_stops_there_and_commits_nothing_more():
    sink = ListSink()

    def stop_after_three(result, stats):
        if stats.frames == 3:
            raise KeyboardInterrupt  # the caller's own code stops the survey

    with pytest.raises(KeyboardInterrupt):
        run(frames(40), Chain(), [sink], workers=2, make_measuring=Chain, on_frame=stop_after_three)
    assert sink.frames == [0, 1, 2]


class ThreadCountingChain(Chain):
    """Records how many threads OpenCV would split a call over while it measures."""

    seen: list[int] = []

    def measure(self, frame, timings):
        import cv2

        ThreadCountingChain.seen.append(cv2.getNumThreads())
        return super().measure(frame, timings)


@pytest.mark.parametrize("workers", [1, 2])
def test_opencv_runs_on_the_callers_thread_while_workers_measure_side_by_side(workers):
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        ThreadCountingChain.seen = []
        run(frames(10), ThreadCountingChain(), [ListSink()], workers=workers, make_measuring=ThreadCountingChain)
        assert set(ThreadCountingChain.seen) == ({1} if workers > 1 else {3})
        assert cv2.getNumThreads() == 3  # its pool back after the survey
    finally:
        cv2.setNumThreads(before)
