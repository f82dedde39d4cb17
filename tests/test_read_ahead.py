"""Reading ahead of measuring: frames in order, errors where they happened, memory bounded, the reader
stopped before the source closes, and a survey's outputs the same with and without it."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from fieldsize.errors import SourceError
from fieldsize.read_ahead import ReadAhead


def test_items_come_in_order_and_the_input_is_read_once():
    with ReadAhead(range(50), depth=3) as ahead:
        assert list(ahead) == list(range(50))
        assert list(ahead) == []


def test_an_error_of_the_reader_is_raised_after_every_item_before_it():
    def broken():
        yield from range(5)
        raise SourceError("the recording is truncated at frame 5")

    got = []
    with pytest.raises(SourceError, match="truncated at frame 5"), ReadAhead(broken()) as ahead:
        for item in ahead:
            got.append(item)
    assert got == [0, 1, 2, 3, 4]


def test_the_reader_stays_at_most_depth_items_ahead():
    read = []
    released = threading.Event()

    def counted():
        for i in range(100):
            read.append(i)
            yield i

    with ReadAhead(counted(), depth=2) as ahead:
        assert next(ahead) == 0
        for _ in range(50):  # give the reader time to fill the queue
            released.wait(0.01)
        # taken: 1, queued: 2, and the reader may hold one more it could not queue yet
        assert len(read) <= 1 + 2 + 1


def test_leaving_early_stops_the_reader_and_runs_the_input_clean_up_in_its_thread():
    closed = threading.Event()

    def endless():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    ahead = ReadAhead(endless(), depth=2)
    with ahead:
        assert [next(ahead) for _ in range(3)] == [0, 1, 2]
    assert closed.is_set()  # stopped and cleaned up before the with block ended (the source closes after)
    assert not ahead._thread.is_alive()


def test_a_survey_writes_the_same_detections_with_and_without_reading_ahead(tmp_path: Path, lab_recording):
    from fieldsize.survey import survey

    outputs = {}
    for ahead in (0, 3):
        stats, out = survey(str(lab_recording), "tomato-d435", tmp_path / f"ahead{ahead}", rerun=False,
                            read_ahead=ahead)
        outputs[ahead] = out.detections_csv.read_bytes(), out.fruits_csv.read_bytes()
        assert stats.frames == 6
    assert outputs[0] == outputs[3]
