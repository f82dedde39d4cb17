import numpy as np
import pytest
from conftest import make_intrinsics

from fieldsize.geometry import deproject, project, register_depth, thin_lens_size
from fieldsize.types import Extrinsics

D435_COLOR = make_intrinsics(640, 480, 615.0, 614.0, cx=321.5, cy=239.2)


@pytest.mark.parametrize("coeffs", [(0, 0, 0, 0, 0), (0.1, -0.05, 0.001, -0.002, 0.01)])
def test_deproject_project_round_trip(coeffs):
    intr = make_intrinsics(640, 480, 615.0, 614.0, cx=321.5, cy=239.2, coeffs=coeffs)
    rng = np.random.default_rng(1)
    uv = rng.uniform([20, 20], [620, 460], size=(50, 2))
    z = rng.uniform(300, 2000, size=50)
    points = deproject(intr, uv, z)
    np.testing.assert_allclose(points[:, 2], z)
    np.testing.assert_allclose(project(intr, points), uv, atol=1e-3)


def test_deproject_principal_point_is_on_axis():
    p = deproject(D435_COLOR, [[321.5, 239.2]], [500.0])
    np.testing.assert_allclose(p, [[0.0, 0.0, 500.0]], atol=1e-9)


def test_project_behind_camera_is_nan():
    assert np.isnan(project(D435_COLOR, [[0.0, 0.0, -1.0]])).all()


def test_thin_lens_matches_projection_of_a_known_object():
    # A 70 mm wide object at 400 mm spans f * 70 / 400 pixels; thin lens inverts that exactly.
    w_px = D435_COLOR.fx * 70.0 / 400.0
    assert thin_lens_size(400.0, w_px, D435_COLOR.fx) == pytest.approx(70.0)
    np.testing.assert_allclose(thin_lens_size([400, 800], [w_px, w_px / 2], D435_COLOR.fx), [70.0, 70.0])


def test_register_depth_identity_is_unchanged():
    depth = np.full((480, 640), 800, np.uint16)
    depth[100:200, 100:300] = 500
    out = register_depth(depth, D435_COLOR, D435_COLOR, Extrinsics.identity(), 0.001)
    np.testing.assert_array_equal(out, depth)


def test_register_depth_shifts_by_disparity_and_keeps_nearest():
    depth_intr = make_intrinsics(640, 480, 385.0, cx=320.0, cy=240.0)
    color_intr = make_intrinsics(640, 480, 615.0, cx=320.0, cy=240.0)
    ext = Extrinsics(np.eye(3), [0.015, 0.0, 0.0])  # depth camera 15 mm left of colour
    depth = np.full((480, 640), 2000, np.uint16)
    depth[200:280, 300:340] = 500  # a near box in front of a far wall
    out = register_depth(depth, depth_intr, color_intr, ext, 0.001)
    # The near box's left edge, u_d=300 at 500 mm, lands at u_c = 615 * ((300-320)/385*500 + 15) / 500 + 320.
    x_mm = (300 - 320) / 385.0 * 500.0 + 15.0
    u_expected = 615.0 * x_mm / 500.0 + 320.0
    row = out[240]
    near = np.nonzero(row == 500)[0]
    assert abs(near.min() - u_expected) <= 1.0
    # Far wall pixels keep their value; nothing behind the box overwrote it.
    assert row[10] == 2000 and (row[near] == 500).all()
