import numpy as np
import pytest
from conftest import make_frame, make_intrinsics

from fieldsize.types import DepthSamples, Detections, Flag, Frame, FrameResult, Measurements


def dets(n):
    return Detections(
        xyxy=np.tile([10.0, 20.0, 50.0, 70.0], (n, 1)),
        confidence=np.linspace(0.1, 0.9, n),
        class_id=np.zeros(n, int),
        class_name=["tomato"] * n,
    )


def test_detections_boolean_indexing_and_empty():
    d = dets(5)
    kept = d[d.confidence > 0.5]
    assert len(kept) == 2 and (kept.confidence > 0.5).all()
    assert len(Detections.empty()) == 0
    assert d.center[0].tolist() == [30.0, 45.0] and d.wh[0].tolist() == [40.0, 50.0]


def test_detections_reject_mismatched_lengths_and_inverted_boxes():
    with pytest.raises(ValueError, match="confidence"):
        Detections(np.zeros((3, 4)), np.zeros(2), np.zeros(3), ["a"] * 3)
    with pytest.raises(ValueError, match="x2 >= x1"):
        Detections(np.array([[10, 0, 5, 5]]), [1.0], [0], ["a"])


def test_flags_are_described_and_combined():
    d = dets(2).with_flags(np.array([True, False]), Flag.EDGE_CUT)
    assert Flag.describe(d.flags[0] | Flag.NO_DEPTH) == "no_depth|edge_cut"
    assert Flag.describe(d.flags[1]) == ""


def test_frame_validates_shapes():
    intr = make_intrinsics(64, 48, 50, cx=32, cy=24)
    color = np.zeros((48, 64, 3), np.uint8)
    Frame(0, 0.0, color, np.zeros((48, 64), np.uint16), 0.001, intr)
    with pytest.raises(ValueError, match="frame.depth"):
        Frame(0, 0.0, color, np.zeros((48, 60), np.uint16), 0.001, intr)
    with pytest.raises(ValueError, match="uint16"):
        Frame(0, 0.0, color, np.zeros((48, 64), np.float32), 0.001, intr)


def test_frame_result_requires_aligned_records():
    frame = make_frame(intrinsics=make_intrinsics(64, 48, 50, cx=32, cy=24))  # black, no depth
    samples = DepthSamples(np.zeros(2), np.ones(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="2 detections but 2 samples and 0 measurements"):
        FrameResult(frame, dets(2), samples, Measurements.empty())
