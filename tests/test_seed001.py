"""Seed 001 (Kong et al.): RGB-only ranging, `known-size` and `monocular-onnx`, on frames and ONNX models built here.

The ONNX test models average the three input channels (ReduceMean), so with mean 0 and std 1/255 their
relative depth r is the image's grey level: the image itself is the depth map the test wants.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from conftest import flat_wall_mm, make_detections, make_intrinsics
from conftest import make_frame as frame_of
from onnx import TensorProto, helper

from fieldsize import registry
from fieldsize.errors import ConfigError
from fieldsize.geometry import deproject
from fieldsize.types import CameraIntrinsics, Detections, Flag, Frame
from fieldsize_builtin.samplers.center_point import CenterPoint
from fieldsize_builtin.samplers.known_size import KnownSize
from fieldsize_builtin.samplers.monocular_onnx import MonocularOnnx, paper_vmax, preprocess, robust_scale_shift
from fieldsize_builtin.sizers.bbox_thin_lens import BBoxThinLens

W, H, F = 160, 120, 300.0
INTR = make_intrinsics(W, H, F)
VV, UU = np.mgrid[0:H, 0:W]
GREY = {"mean": (0.0, 0.0, 0.0), "std": (1 / 255, 1 / 255, 1 / 255)}  # the test models' r = grey level
EQ5 = 8 * 0.075 * 367.749  # 8 B Fx with the paper's constants: 220.6494 (metres times relative depth)


def make_frame(
    grey: np.ndarray | None = None, depth_mm: np.ndarray | None = None, index: int = 0, intr: CameraIntrinsics = INTR
) -> Frame:
    """A grey image (each channel the grey level, rounded and clipped to 0..255), depth in mm or none."""
    grey = np.zeros((intr.height, intr.width)) if grey is None else grey
    color = np.repeat(np.clip(np.round(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    return frame_of(color, depth_mm=depth_mm, intrinsics=intr, index=index)


def boxes(*xyxy: list[float] | np.ndarray) -> Detections:
    return make_detections(*xyxy, class_name="citrus")


def centred_box(u: float, v: float, w: float, h: float) -> list[float]:
    """Box in pixel-edge coordinates around intrinsics pixel (u, v): edges are centres + 0.5."""
    return [u + 0.5 - w / 2, v + 0.5 - h / 2, u + 0.5 + w / 2, v + 0.5 + h / 2]


def save_model(
    path: Path,
    nodes: list[onnx.NodeProto],
    input_shape: list[int | str],
    output_shape: list[int | str] | None,
) -> Path:
    """A one-input ('image'), one-output ('depth') model; output_shape None declares no shape at all."""
    out = (
        helper.make_tensor_value_info("depth", TensorProto.FLOAT, output_shape)
        if output_shape is not None
        else helper.make_value_info("depth", helper.make_tensor_type_proto(TensorProto.FLOAT, shape=None))
    )
    graph = helper.make_graph(
        nodes, "test", [helper.make_tensor_value_info("image", TensorProto.FLOAT, input_shape)], [out]
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, path)
    return path


def grey_model(path: Path, h: int = H, w: int = W, *, keepdims: bool = True, pool: int = 1) -> Path:
    """r = mean of the channels ([1, 1, h, w], or [1, h, w] without keepdims), optionally pool x pool averaged."""
    nodes = [helper.make_node("ReduceMean", ["image"], ["mean"], axes=[1], keepdims=1)]
    shape: list[int | str] = [1, 1, h // pool, w // pool]
    last = "mean"
    if pool > 1:
        pooling = helper.make_node("AveragePool", [last], ["pooled"], kernel_shape=[pool, pool], strides=[pool, pool])
        nodes.append(pooling)
        last = "pooled"
    if keepdims:
        nodes.append(helper.make_node("Identity", [last], ["depth"]))
    else:
        axis = helper.make_node("Constant", [], ["axis1"], value=helper.make_tensor("a", TensorProto.INT64, [1], [1]))
        nodes += [axis, helper.make_node("Squeeze", [last, "axis1"], ["depth"])]
        shape = [1, h // pool, w // pool]
    return save_model(path, nodes, [1, 3, h, w], shape)


def monocular(model: Path, **options: object) -> MonocularOnnx:
    return MonocularOnnx(MonocularOnnx.Config.model_validate({"model": model, **GREY, **options}))


# ---------------------------------------------------------------- known-size


def test_known_size_puts_a_70mm_fruit_seen_35px_wide_at_600mm_without_any_depth():
    frame = make_frame()  # all-zero depth
    assert not frame.depth.any()
    det = boxes(centred_box(100, 50, 35, 35))
    s = KnownSize(KnownSize.Config(expected_size_mm=70)).sample(frame, det)
    assert s.depth_mm.tolist() == [600.0]
    assert s.valid_fraction.tolist() == [1.0] and s.flags.tolist() == [0]
    np.testing.assert_allclose(s.pixel, [[100, 50]])
    np.testing.assert_allclose(s.center_mm, deproject(INTR, np.array([[100.0, 50.0]]), np.array([600.0])))
    assert s.radius_mm.tolist() == [35.0]


def test_known_size_on_a_rendered_sphere_is_within_one_pixel_of_rounding():
    """A 70 mm sphere centred 600 mm away, drawn as the disc it projects to; its box is whole pixels."""
    rho = F * 35.0 / np.sqrt(600.0**2 - 35.0**2)  # on-axis silhouette radius in pixels: 17.53
    inside = (UU - 79.5) ** 2 + (VV - 59.5) ** 2 <= rho**2
    rows, cols = np.nonzero(inside)
    det = boxes([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
    z = KnownSize(KnownSize.Config(axis="width")).sample(make_frame(), det).depth_mm[0]
    width_px = cols.max() + 1 - cols.min()
    assert width_px in (35, 36)
    assert abs(z - 600.0) <= 600.0 / width_px  # one pixel of the box's width


@pytest.mark.parametrize(
    ("axis", "expected"),
    [("width", 600.0), ("height", 800.0), ("max", 600.0), ("mean", 685.714), ("diagonal", 678.823)],
)
def test_known_size_axis_options_on_a_box_cut_at_the_bottom(axis, expected):
    """35 x 28 px with fx = 300, fy = 320: the width sees the whole 70 mm fruit at 600 mm, the height is cut."""
    intr = make_intrinsics(W, H, 300.0, 320.0)  # principal point (79.5, 59.5)
    det = boxes(centred_box(80, 60, 35, 28))
    s = KnownSize(KnownSize.Config(expected_size_mm=70, axis=axis)).sample(make_frame(intr=intr), det)
    assert s.depth_mm[0] == pytest.approx(expected, abs=1e-3)


def test_known_size_sizes_are_circular_they_return_the_expected_size():
    det = boxes(centred_box(50, 50, 20, 20), centred_box(110, 60, 50, 40))  # two very different fruit
    frame = make_frame()
    s = KnownSize(KnownSize.Config(expected_size_mm=70, axis="width")).sample(frame, det)
    m = BBoxThinLens(BBoxThinLens.Config()).size(frame, det, s)
    np.testing.assert_allclose(m.width_mm, [70.0, 70.0])
    np.testing.assert_allclose(m.height_mm, [70.0, 56.0])


def test_known_size_gives_no_depth_for_an_empty_box_and_nothing_for_no_detections():
    frame = make_frame()
    s = KnownSize(KnownSize.Config()).sample(frame, boxes([40, 40, 40, 40], centred_box(80, 60, 14, 14)))
    assert np.isnan(s.depth_mm[0]) and s.flags[0] == Flag.NO_DEPTH and s.valid_fraction[0] == 0.0
    assert s.depth_mm[1] == pytest.approx(1500.0)
    assert len(KnownSize(KnownSize.Config()).sample(frame, Detections.empty())) == 0


def test_known_size_is_biased_by_the_fruit_size_ratio_while_a_depth_sampler_is_not():
    """Seed 001, Table 5: geometric ranging assumes the average fruit, so its error follows the size ratio.

    Citrus of 60 to 80 mm at the paper's 30, 45 and 60 cm, each seen by an exact box (the sphere's
    silhouette) and by a depth camera (the sphere's front surface). known-size with 70 mm puts a fruit of
    diameter S at Z * 70 / S; the depth camera's centre pixel reads the front surface whatever S is.
    """
    intr = make_intrinsics(W, H, 150.0, cx=80.0, cy=60.0)  # each fruit on the optical axis
    known = KnownSize(KnownSize.Config(expected_size_mm=70, axis="width"))
    depth_sampler = CenterPoint(CenterPoint.Config())
    rho2 = (UU - 80.0) ** 2 + (VV - 60.0) ** 2
    rows = []
    for z in (300.0, 450.0, 600.0):
        for size in (60.0, 65.0, 70.0, 75.0, 80.0):
            r = size / 2
            rho = 150.0 * r / np.sqrt(z**2 - r**2)
            depth = flat_wall_mm(intr, 1800.0)  # the paper's deepest scene distance
            inside = rho2 <= rho**2
            depth[inside] = z - r + r * (1 - np.sqrt(1 - rho2[inside] / rho**2))  # its front, apex on the axis
            frame = make_frame(depth_mm=depth, intr=intr)
            det = boxes(centred_box(80.0, 60.0, 2 * rho, 2 * rho))
            rows.append((z, size, known.sample(frame, det).depth_mm[0], depth_sampler.sample(frame, det).depth_mm[0]))
    z, size, by_size, by_depth = map(np.array, zip(*rows))
    # known-size: exactly the pinhole relation on the silhouette, Z * (70 / S) to within the sphere's
    # sqrt(1 - (R/Z)^2) (under 1 %), so a 60 mm fruit at 60 cm comes out 10 cm too far
    np.testing.assert_allclose(by_size, 70.0 / size * np.sqrt(z**2 - (size / 2) ** 2), rtol=1e-9)
    np.testing.assert_allclose(by_size / z, 70.0 / size, rtol=0.01)
    assert by_size[(z == 600) & (size == 60)][0] == pytest.approx(700.0, abs=2.0)
    error_size = np.abs(by_size - z)
    assert error_size[size == 70].max() < 3.0 and error_size[size != 70].min() > 12.0
    # the depth sampler: the front surface, to the millimetre of the depth units, for every fruit size
    np.testing.assert_allclose(by_depth, z - size / 2, atol=0.5)
    assert np.abs(by_depth - (z - size / 2)).mean() < 0.3
    assert error_size.mean() == pytest.approx(39.6, abs=0.1)  # mm, over fruit 70 mm +-10 mm at 30-60 cm


# ---------------------------------------------------------------- monocular-onnx: preprocessing and maps


def test_preprocess_stretches_to_the_input_and_normalises_like_midas():
    color = np.zeros((H, W, 3), np.uint8)
    color[:] = (200, 100, 50)
    blob, (rows, cols) = preprocess(
        color, (64, 48), keep_aspect=False, mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225)
    )
    assert blob.shape == (1, 3, 64, 48) and blob.dtype == np.float32
    assert (rows, cols) == (slice(0, 64), slice(0, 48))
    expected = [(200 / 255 - 0.485) / 0.229, (100 / 255 - 0.456) / 0.224, (50 / 255 - 0.406) / 0.225]
    np.testing.assert_allclose(blob[0, :, 10, 10], expected, rtol=1e-6)
    assert np.ptp(blob, axis=(2, 3)).max() < 1e-6


def test_preprocess_keep_aspect_centres_the_frame_and_pads_with_the_mean_colour():
    color = np.full((H, W, 3), 255, np.uint8)  # 4:3 into a square input: 64 x 48, 8 rows of padding each side
    blob, (rows, cols) = preprocess(color, (64, 64), keep_aspect=True, mean=(0.5, 0.5, 0.5), std=(0.5, 0.5, 0.5))
    assert (rows, cols) == (slice(8, 56), slice(0, 64))
    assert (blob[0, :, :8] == 0).all() and (blob[0, :, 56:] == 0).all()
    assert (blob[0, :, 8:56] == 1.0).all()


@pytest.mark.parametrize(
    ("input_hw", "pool", "keepdims", "keep_aspect"),
    [
        ((H, W), 1, True, False),  # the frame's own size: no resizing at all
        ((60, 80), 1, True, False),  # half size, [1, 1, H, W]
        ((60, 80), 1, False, False),  # half size, [1, H, W]
        ((64, 96), 2, True, False),  # an output half the input's size, stretched aspect
        ((64, 64), 1, True, True),  # letterboxed: the padded rows are cut off before resizing back
    ],
)
def test_map_is_resized_back_to_the_frame(tmp_path, input_hw, pool, keepdims, keep_aspect):
    """A planar ramp in the image comes back as the same ramp at frame size, whatever the network size."""
    ramp = 40.0 + 0.5 * UU + 0.6 * VV  # grey 40 .. 151
    model = grey_model(tmp_path / "grey.onnx", *input_hw, keepdims=keepdims, pool=pool)
    sampler = monocular(model, output="depth", scale=1.0, keep_aspect=keep_aspect)
    frame = make_frame(ramp)
    depth = sampler.depth_map_mm(frame)  # z = r
    assert depth.shape == (H, W)
    inner = (slice(4, H - 4), slice(4, W - 4))  # the border rows clamp in the resize
    np.testing.assert_allclose(depth[inner], np.round(ramp)[inner], atol=0.75)
    s = sampler.sample(frame, boxes(centred_box(100, 30, 20, 20)))
    assert s.depth_mm[0] == pytest.approx(40 + 50 + 18, abs=0.75)
    assert s.valid_fraction[0] == 1.0


# ---------------------------------------------------------------- monocular-onnx: calibrations


def patches_frame(background: float, patches: list[tuple[int, int, float]]) -> Frame:
    """Uniform grey with 21 x 21 px squares of other greys centred at (u, v)."""
    grey = np.full((H, W), background)
    for u, v, g in patches:
        grey[v - 10 : v + 11, u - 10 : u + 11] = g
    return make_frame(grey)


def test_paper_calibration_eq5_on_table_2_numbers(tmp_path):
    """d = 8 B Fx / (Vmax - v) with B = 0.075 m, Fx = 367.749: Table 2's 60 cm Vmax (412.75) and v = 45.

    By hand: 8 * 0.075 * 367.749 = 220.6494; 220.6494 / (412.75 - 45) = 0.599998 m. Table 2's 30 cm
    Vmax (749.54) with v = 14: 220.6494 / 735.54 = 0.299983 m. v at or above Vmax has no distance.
    """
    model = grey_model(tmp_path / "grey.onnx")
    frame = patches_frame(100, [(30, 30, 45), (80, 60, 14), (130, 90, 250)])
    det = boxes(centred_box(30, 30, 20, 20), centred_box(80, 60, 20, 20), centred_box(130, 90, 20, 20))
    at_60 = monocular(model, calibration="paper", Vmax=412.75).sample(frame, det)
    assert at_60.depth_mm[0] == pytest.approx(599.998, abs=0.01)
    assert at_60.depth_mm[1] == pytest.approx(1000 * EQ5 / (412.75 - 14), abs=0.01)
    assert at_60.depth_mm[2] == pytest.approx(1000 * EQ5 / (412.75 - 250), abs=0.01)
    assert at_60.flags.tolist() == [0, 0, 0]
    low = monocular(model, calibration="paper", Vmax=200.0).sample(frame, det)
    assert low.depth_mm[0] == pytest.approx(1000 * EQ5 / (200 - 45), abs=0.01)
    assert np.isnan(low.depth_mm[2]) and low.flags.tolist() == [0, 0, Flag.NO_DEPTH]
    at_30 = monocular(model, calibration="paper", Vmax=749.54).sample(frame, det)
    assert at_30.depth_mm[1] == pytest.approx(299.983, abs=0.01)
    # the paper's constants are options: twice the baseline, twice the distance
    doubled = monocular(model, calibration="paper", Vmax=412.75, B=0.15).sample(frame, det)
    assert doubled.depth_mm[0] == pytest.approx(2 * 599.998, abs=0.02)
    # the calibration step: the Vmax that gives a measured distance, as Table 2 was made
    assert paper_vmax(0.60, 45.0) == pytest.approx(412.75, abs=0.01)
    assert paper_vmax(0.30, 14.0) == pytest.approx(749.54, abs=0.2)


def test_scale_and_shift_in_inverse_depth_and_in_depth(tmp_path):
    model = grey_model(tmp_path / "grey.onnx")
    frame = patches_frame(20, [(40, 40, 200), (120, 80, 100)])
    det = boxes(centred_box(40, 40, 20, 20), centred_box(120, 80, 20, 20))
    inverse = monocular(model, scale=1e-5).sample(frame, det)  # z = 1 / (1e-5 * r) mm
    np.testing.assert_allclose(inverse.depth_mm, [500.0, 1000.0], rtol=1e-6)
    shifted = monocular(model, scale=1e-5, shift=5e-4).sample(frame, det)
    np.testing.assert_allclose(shifted.depth_mm, [400.0, 2000.0 / 3.0], rtol=1e-6)
    depth = monocular(model, output="depth", scale=2.0, shift=100.0).sample(frame, det)
    np.testing.assert_allclose(depth.depth_mm, [500.0, 300.0], rtol=1e-6)
    behind = monocular(model, scale=1e-5, shift=-1.5e-3).sample(frame, det)  # 1e-5 * 100 - 1.5e-3 < 0
    assert behind.depth_mm[0] == pytest.approx(2000.0) and np.isnan(behind.depth_mm[1])
    assert behind.valid_fraction.tolist() == [1.0, 0.0]


def test_window_median_ignores_a_one_pixel_highlight_at_the_centre(tmp_path):
    model = grey_model(tmp_path / "grey.onnx")
    grey = np.full((H, W), 100.0)
    grey[60, 80] = 250.0  # a specular highlight on the centre pixel
    frame = make_frame(grey)
    det = boxes(centred_box(80, 60, 30, 30))
    centre = monocular(model, output="depth", scale=1.0)
    assert centre.sample(frame, det).depth_mm[0] == pytest.approx(250.0)
    window = monocular(model, output="depth", scale=1.0, window_px=2)
    assert window.sample(frame, det).depth_mm[0] == pytest.approx(100.0)


# ---------------------------------------------------------------- monocular-onnx: per-frame fit

S_TRUE, T_TRUE = 2e-5, 2e-4  # 1/z_mm = S r + T: grey 20 is 1667 mm, grey 150 is 312.5 mm


@pytest.fixture(scope="module")
def sparse_scene() -> tuple[Frame, Detections, float, np.ndarray, np.ndarray]:
    """A tilted background and a fruit, whose depth the network knows up to a scale and shift; a depth
    camera with 4 % of its pixels, a fifth of them wrong, and a hole where the fruit's centre is."""
    rng = np.random.default_rng(1)
    grey = np.round(20.0 + 0.5 * UU)
    fruit = (UU - 60) ** 2 + (VV - 50) ** 2 <= 15**2
    grey[fruit] = 150.0
    z = 1.0 / (S_TRUE * grey + T_TRUE)
    depth = np.where(rng.random((H, W)) < 0.04, z, 0.0)
    depth[(UU - 60) ** 2 + (VV - 50) ** 2 <= 5**2] = 0.0
    bad = (depth > 0) & (rng.random((H, W)) < 0.2)
    depth[bad] = rng.uniform(250, 3000, int(bad.sum()))
    frame = make_frame(grey, depth_mm=depth)
    rows, cols = np.nonzero(frame.depth)
    truth_mm = 1.0 / (S_TRUE * 150 + T_TRUE)
    return frame, boxes(centred_box(60, 50, 31, 31)), truth_mm, grey[rows, cols], 1.0 / frame.depth[rows, cols]


def test_robust_fit_recovers_scale_and_shift_where_least_squares_does_not(sparse_scene):
    _, _, _, r, inverse_z = sparse_scene
    s, t = robust_scale_shift(r, inverse_z)
    assert s == pytest.approx(S_TRUE, rel=0.005) and t == pytest.approx(T_TRUE, rel=0.01)
    (s_ls, t_ls), *_ = np.linalg.lstsq(np.stack([r, np.ones_like(r)], 1), inverse_z, rcond=None)
    assert abs(s_ls / S_TRUE - 1) > 0.1 and abs(t_ls / T_TRUE - 1) > 0.5  # the outliers pull plain least squares
    assert robust_scale_shift(np.full(10, 3.0), np.arange(10.0)) is None  # no unique fit


def test_per_frame_fit_fills_the_hole_at_the_fruit_centre_with_metric_depth(tmp_path, sparse_scene):
    frame, det, truth_mm, _, _ = sparse_scene
    assert frame.depth[50, 60] == 0  # the depth camera has nothing at the box centre
    model = grey_model(tmp_path / "grey.onnx")
    fitted = monocular(model, fit="per_frame").sample(frame, det)  # no fixed calibration at all
    assert fitted.depth_mm[0] == pytest.approx(truth_mm, abs=1.0)
    assert fitted.flags[0] == 0 and fitted.valid_fraction[0] == 1.0
    unfitted = monocular(model, scale=1.0).sample(frame, det)
    assert unfitted.depth_mm[0] == pytest.approx(1 / 150, rel=1e-6)  # z = 1 / r: meaningless without a fit
    # with no depth camera the fit falls back to the fixed calibration, or to no depth without one
    rgb_only = make_frame(frame.color[..., 0].astype(float))
    assert monocular(model, fit="per_frame", scale=S_TRUE, shift=T_TRUE).sample(rgb_only, det).depth_mm[0] == (
        pytest.approx(truth_mm, rel=1e-5)
    )
    blind = monocular(model, fit="per_frame").sample(rgb_only, det)
    assert np.isnan(blind.depth_mm[0]) and blind.flags[0] == Flag.NO_DEPTH and blind.valid_fraction[0] == 0.0


def test_per_frame_fit_in_depth_space_and_for_the_paper_form(tmp_path):
    """Depth models fit z = s r + t; the paper's eq. 5 is affine in inverse depth, so its fit is too."""
    model = grey_model(tmp_path / "grey.onnx")
    grey = np.round(20.0 + 0.5 * UU + 0.3 * VV)
    det = boxes(centred_box(100, 70, 11, 11))
    linear = make_frame(grey, depth_mm=np.where((UU + VV) % 7 == 0, 3.0 * grey + 200.0, 0.0))
    assert monocular(model, output="depth", fit="per_frame").sample(linear, det).depth_mm[0] == (
        pytest.approx(3.0 * grey[70, 100] + 200.0, abs=0.5)
    )
    # a scene that eq. 5 with Vmax = 412.75 describes exactly: the fit recovers it from a wrong Vmax
    eq5 = make_frame(grey, depth_mm=np.where((UU + VV) % 7 == 0, 1000 * EQ5 / (412.75 - grey), 0.0))
    wrong = monocular(model, calibration="paper", Vmax=600.0, fit="per_frame").sample(eq5, det)
    assert wrong.depth_mm[0] == pytest.approx(1000 * EQ5 / (412.75 - grey[70, 100]), rel=2e-3)


# ---------------------------------------------------------------- monocular-onnx: once a frame, errors


def test_the_network_runs_once_a_frame_whatever_the_number_of_detections(tmp_path, monkeypatch):
    sampler = monocular(grey_model(tmp_path / "grey.onnx"), output="depth", scale=1.0)
    runs = []
    original = ort.InferenceSession.run

    def counting(self, *args, **kwargs):
        runs.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(ort.InferenceSession, "run", counting)
    frame = patches_frame(100, [(40, 40, 50)])
    many = boxes(*[centred_box(20 + 25 * i, 40, 16, 16) for i in range(5)])
    assert sampler.sample(frame, many).depth_mm[0:2].tolist() == [100.0, 50.0]
    assert len(runs) == 1
    sampler.sample(frame, many[[0, 1]])
    assert len(runs) == 1  # the same frame again: cached
    sampler.sample(frame, Detections.empty())
    assert len(runs) == 1
    next_frame = patches_frame(100, [(40, 40, 70)])
    next_frame = frame_of(next_frame.color, next_frame.depth, intrinsics=INTR, index=1)  # at 1 / 30 s
    assert sampler.sample(next_frame, many).depth_mm[1] == 70.0
    assert len(runs) == 2
    # another recording's frame 1 (new images, same index) is not mistaken for the cached one
    other = make_frame(np.full((H, W), 30.0), index=1)
    assert sampler.sample(other, many).depth_mm[1] == 30.0
    assert len(runs) == 3


def test_both_samplers_load_by_name_and_a_missing_model_is_a_config_error(tmp_path):
    assert isinstance(registry.load("samplers", "known-size", {"expected_size_mm": 65}), KnownSize)
    model = grey_model(tmp_path / "grey.onnx")
    options = {"model": str(model), "scale": 1e-5, "threads": 1, "providers": "cpu"}
    loaded = registry.load("samplers", "monocular-onnx", options)
    assert isinstance(loaded, MonocularOnnx)
    missing = tmp_path / "midas_small.onnx"
    with pytest.raises(ConfigError, match=r"^sampler\.options\.model: model file not found: .*midas_small\.onnx$"):
        registry.load("samplers", "monocular-onnx", {"model": str(missing), "scale": 1e-5})
    with pytest.raises(ConfigError, match=r"^sampler\.options\.model: model file not found"):
        MonocularOnnx(MonocularOnnx.Config(model=missing, scale=1e-5))
    with pytest.raises(ConfigError, match=r"^sampler\.options\.model: Field required"):
        registry.load("samplers", "monocular-onnx", {})
    with pytest.raises(ConfigError, match=r"^sampler\.options: Value error, calibration 'paper' needs Vmax"):
        registry.load("samplers", "monocular-onnx", {"model": str(model), "calibration": "paper"})
    with pytest.raises(ConfigError, match=r"^sampler\.options: Value error, scale must not be 0"):
        registry.load("samplers", "monocular-onnx", {"model": str(model), "scale": 0})
    with pytest.raises(ConfigError, match=r"^sampler\.options: Value error, calibration 'scale_shift' needs scale"):
        registry.load("samplers", "monocular-onnx", {"model": str(model)})
    with pytest.raises(ConfigError, match=r"^sampler\.options\.axis: "):
        registry.load("samplers", "known-size", {"axis": "depth"})


def test_models_that_are_not_one_relative_depth_map_are_config_errors(tmp_path):
    text = tmp_path / "notes.onnx"
    text.write_text("not a model")
    with pytest.raises(ConfigError, match=r"^sampler\.options\.model: .*notes\.onnx is not a usable ONNX model"):
        monocular(text, scale=1.0)
    identity = [helper.make_node("Identity", ["image"], ["depth"])]
    rgb_out = save_model(tmp_path / "rgb.onnx", identity, [1, 3, H, W], [1, 3, H, W])
    with pytest.raises(ConfigError, match=r"output has shape \[1, 3, 120, 160\]; expected one relative-depth map"):
        monocular(rgb_out, scale=1.0)
    # a model that declares no output shape is checked on a blank run when it is opened
    undeclared = save_model(tmp_path / "undeclared.onnx", identity, [1, 3, H, W], None)
    with pytest.raises(ConfigError, match=r"output has shape \[1, 3, 120, 160\]"):
        monocular(undeclared, scale=1.0)
    grey_in = save_model(tmp_path / "grey_in.onnx", identity, [1, 1, H, W], [1, 1, H, W])
    with pytest.raises(ConfigError, match=r"expected an input of shape \[1, 3, height, width\], got \[1, 1,"):
        monocular(grey_in, scale=1.0)
    dynamic = save_model(
        tmp_path / "dynamic.onnx",
        [helper.make_node("ReduceMean", ["image"], ["depth"], axes=[1], keepdims=1)],
        [1, 3, "h", "w"],
        [1, 1, "h", "w"],
    )
    with pytest.raises(ConfigError, match=r"^sampler\.options\.input_size: the model's input size is dynamic"):
        monocular(dynamic, scale=1.0)
    sampler = monocular(dynamic, input_size=(60, 80), output="depth", scale=1.0)
    assert sampler.sample(patches_frame(90, []), boxes(centred_box(80, 60, 9, 9))).depth_mm[0] == pytest.approx(90.0)
    with pytest.raises(ConfigError, match=r"^sampler\.options\.input_size: the model's input is fixed at \[120, 160\]"):
        monocular(grey_model(tmp_path / "grey.onnx"), input_size=(60, 80), scale=1.0)
