"""Folder and image inputs beyond paired RGB-D frames (issue 11): images of mixed sizes, EXIF orientation,
a single image file, colour without depth, either name of the extrinsic; and profile paths taken from the
profile's folder."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fieldsize import profile as profiles
from fieldsize.cli.app import app
from fieldsize.errors import ConfigError, SourceError
from fieldsize.sources import FolderSource, open_source
from fieldsize.survey import survey

runner = CliRunner()

CAMERA = {"width": 640, "height": 480, "fx": 600.0, "fy": 610.0, "cx": 319.5, "cy": 239.5}

# Colour only: red discs on a grey background, found by the colour detector.
RGB_PROFILE = """\
name: {name}
detector:
  name: color
  options:
    class_name: fruit
    ranges:
      - {{hue_deg: [330, 30], saturation: [0.4, 1.0], value: [0.15, 1.0]}}
    min_area_px: 20
sampler:
  name: {sampler}
sizer:
  name: bbox-thin-lens
depth_check:
  enabled: {depth_check}
recording:
  rerun: false
"""


def write_profile(folder, sampler="known-size", depth_check="false", name="rgb"):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.yaml"
    path.write_text(RGB_PROFILE.format(name=name, sampler=sampler, depth_check=depth_check))
    return path


def fruit_image(width, height):
    image = np.full((height, width, 3), 120, np.uint8)
    cv2.circle(image, (width // 2, height // 2), max(6, width // 10), (30, 30, 220), -1)  # BGR red
    return image


def write_camera(folder, **extra):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "camera.yaml").write_text(yaml.safe_dump({"color": dict(CAMERA), **extra}))


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------ per-image sizes


def test_a_folder_of_mixed_sizes_gets_scaled_intrinsics_and_is_surveyed(tmp_path):
    folder = tmp_path / "mixed"
    write_camera(folder)
    (folder / "color").mkdir()
    (folder / "depth").mkdir()
    for stem, (w, h) in {"a": (640, 480), "b": (320, 240), "c": (1280, 960)}.items():
        cv2.imwrite(str(folder / "color" / f"{stem}.png"), fruit_image(w, h))
        cv2.imwrite(str(folder / "depth" / f"{stem}.png"), np.full((h, w), 800, np.uint16))
    frames = list(FolderSource(folder).frames())
    assert [f.color.shape[:2] for f in frames] == [(480, 640), (240, 320), (960, 1280)]
    small, large = frames[1].intrinsics, frames[2].intrinsics
    assert (small.width, small.height, small.fx, small.fy) == (320, 240, 300.0, 305.0)
    assert small.cx == pytest.approx(159.5) and small.cy == pytest.approx(119.5)  # (c + 0.5) * s - 0.5
    assert (large.fx, large.fy) == (1200.0, 1220.0) and large.cx == pytest.approx(639.5)
    assert frames[0].intrinsics.fx == 600.0
    stats, _ = survey(str(folder), str(write_profile(tmp_path / "p", sampler="spheroid-cap")), tmp_path / "out")
    assert stats.frames == 3


def test_an_aspect_ratio_within_one_percent_is_scaled_and_another_is_refused_in_one_line(tmp_path):
    folder = tmp_path / "aspect"
    write_camera(folder)
    cv2.imwrite(str(folder / "0_color.png"), fruit_image(644, 480))  # 0.6 % wider: scaled
    frame = FolderSource(folder).read(0)
    assert frame.intrinsics.fx == pytest.approx(600.0 * 644 / 640) and frame.intrinsics.fy == 610.0
    cv2.imwrite(str(folder / "0_color.png"), fruit_image(640, 360))
    with pytest.raises(SourceError) as err:
        FolderSource(folder).read(0)
    message = str(err.value)
    assert "\n" not in message
    assert "0_color.png is 640x360 but the colour camera is 640x480 in camera.yaml" in message
    assert "aspect ratios 1.7778 and 1.3333 differ by more than 1%" in message and "per_image" in message


def test_per_image_intrinsics_replace_the_scaled_ones(tmp_path):
    folder = tmp_path / "own"
    own = {"width": 640, "height": 360, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 180.0}
    write_camera(folder, per_image={"wide": own})
    cv2.imwrite(str(folder / "wide.jpg"), fruit_image(640, 360))
    cv2.imwrite(str(folder / "plain.jpg"), fruit_image(320, 240))
    source = FolderSource(folder)
    frames = list(source.frames())
    assert [f.name for f in frames] == ["plain", "wide"]
    assert frames[1].intrinsics.fx == 500.0 and frames[0].intrinsics.fx == 300.0
    write_camera(folder, per_image={"gone": own})
    with pytest.raises(SourceError, match="per_image names images that are not there: gone"):
        FolderSource(folder)


# ------------------------------------------------------------------ EXIF orientation


def jpeg_with_orientation(path, bgr, orientation):
    """A JPEG whose APP1 segment holds a minimal EXIF block: IFD0 with the Orientation tag alone."""
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    tiff = b"MM\x00\x2a" + struct.pack(">I", 8) + struct.pack(">H", 1)
    tiff += struct.pack(">HHI", 0x0112, 3, 1) + struct.pack(">HH", orientation, 0) + struct.pack(">I", 0)
    app1 = b"Exif\x00\x00" + tiff
    jpeg = data.tobytes()
    path.write_bytes(jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + jpeg[2:])
    return path


def test_an_exif_rotated_jpeg_is_read_upright_with_its_intrinsics_turned(tmp_path):
    folder = tmp_path / "phone"
    stored = np.full((40, 60, 3), 90, np.uint8)  # stored landscape, 60x40
    stored[:10, :15] = (255, 255, 255)  # a white block in the stored image's top-left corner
    camera = {"width": 60, "height": 40, "fx": 50.0, "fy": 52.0, "cx": 31.0, "cy": 18.0}
    folder.mkdir()
    (folder / "camera.yaml").write_text(yaml.safe_dump({"color": camera}))
    path = jpeg_with_orientation(folder / "IMG_0001.jpg", stored, 6)  # 6: turn 90 degrees clockwise to view
    frame = open_source(str(path)).read(0)
    assert frame.color.shape == (60, 40, 3)  # upright: portrait
    upright = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)  # OpenCV's own turn
    assert upright.shape == (60, 40, 3)
    np.testing.assert_array_equal(frame.color, upright)
    assert frame.color[:10, -10:].mean() > 200  # the stored top-left corner is now top-right
    intr = frame.intrinsics
    assert (intr.width, intr.height, intr.fx, intr.fy) == (40, 60, 52.0, 50.0)
    assert (intr.cx, intr.cy) == (40 - 1 - 18.0, 31.0)
    # The same point seen in both images: stored pixel (u, v) is upright pixel (H - 1 - v, u).
    u, v = 45.0, 5.0
    x, y = (u - 31.0) / 50.0, (v - 18.0) / 52.0  # its ray in the stored camera
    assert (intr.fx * -y + intr.cx, intr.fy * x + intr.cy) == pytest.approx((40 - 1 - v, u))
    # camera.yaml may describe the upright image instead: then it is used as it is.
    (folder / "camera.yaml").write_text(yaml.safe_dump({"color": {**camera, "width": 40, "height": 60}}))
    frame = open_source(str(path)).read(0)
    assert (frame.intrinsics.width, frame.intrinsics.fx, frame.intrinsics.cx) == (40, 50.0, 31.0)


# ------------------------------------------------------------------ a single image, colour without depth


def test_a_single_image_file_is_an_input_with_camera_yaml_beside_it(tmp_path):
    folder = tmp_path / "one"
    write_camera(folder)
    photo = folder / "photo.jpg"
    cv2.imwrite(str(photo), fruit_image(320, 240))
    source = open_source(str(photo))
    assert source.has_depth is False and source.info["depth"] is False
    (frame,) = list(source.frames())
    assert frame.name == "photo" and frame.intrinsics.fx == 300.0
    assert frame.depth.dtype == np.uint16 and frame.depth.shape == (240, 320) and not frame.depth.any()
    result = invoke("survey", photo, "-p", write_profile(tmp_path / "p"), "--out", tmp_path / "out", "-q")
    assert result.exit_code == 0, result.output
    assert len((tmp_path / "out" / "detections.csv").read_text().splitlines()) == 2  # header + the fruit
    (folder / "camera.yaml").unlink()
    with pytest.raises(SourceError) as err:
        open_source(str(photo))
    assert str(err.value).startswith(f"no camera.yaml beside {photo}: an image needs its camera's intrinsics, e.g.")
    assert "color: {width: 4032, height: 3024, fx:" in str(err.value)


@pytest.mark.parametrize("layout", ["color-folder", "plain-images", "color-suffix"])
def test_a_folder_without_depth_gives_frames_with_zero_depth(tmp_path, layout):
    folder = tmp_path / layout
    write_camera(folder)
    names = {"color-folder": "color/{}.png", "plain-images": "{}.jpg", "color-suffix": "{}_color.png"}[layout]
    for stem in ("f2", "f10"):
        (folder / names.format(stem)).parent.mkdir(exist_ok=True)
        cv2.imwrite(str(folder / names.format(stem)), fruit_image(640, 480))
    source = FolderSource(folder)
    assert source.has_depth is False and "no depth" in source.layout
    frames = list(source.frames())
    assert [f.name.removesuffix("_color") for f in frames] == ["f2", "f10"]
    assert all(f.depth.shape == (480, 640) and not f.depth.any() for f in frames)


def test_a_folder_without_depth_is_surveyed_with_a_depth_free_sampler_and_refused_with_another(tmp_path):
    folder = tmp_path / "photos"
    write_camera(folder)
    for stem in ("a", "b"):
        cv2.imwrite(str(folder / f"{stem}.jpg"), fruit_image(640, 480))
    warnings = []
    stats, outputs = survey(
        str(folder), str(write_profile(tmp_path / "p", depth_check="true")), tmp_path / "ok", on_warning=warnings.append
    )
    assert stats.frames == 2 and stats.detections == 2 and stats.sized == 2
    assert warnings == [f"{folder} has no depth: the profile's depth check is off for this survey"]
    result = invoke("survey", folder, "-p", write_profile(tmp_path / "p", sampler="known-size", name="b"),
                    "--out", tmp_path / "cli", "-q")
    assert result.exit_code == 0, result.output
    depth_profile = write_profile(tmp_path / "p", sampler="spheroid-cap", name="depth")
    result = invoke("survey", folder, "-p", depth_profile, "--out", tmp_path / "refused", "-q")
    assert result.exit_code != 0
    line = next(line for line in result.output.splitlines() if "needs depth" in line)
    assert "this profile's sampler 'spheroid-cap' needs depth; the input has none" in line
    assert "use a profile whose sampler needs no depth, e.g. one with sampler 'known-size'" in line
    assert not (tmp_path / "refused" / "detections.csv").exists()


def test_samplers_declare_whether_they_need_depth():
    from fieldsize import registry

    declared = {info.name: getattr(info.cls, "needs_depth", True) for info in registry.discover(["samplers"]) if info.ok}
    assert declared["known-size"] is False and declared["monocular-onnx"] is False
    assert declared["spheroid-cap"] is True and declared["bbox-median"] is True


# ------------------------------------------------------------------ the extrinsic under either name


def test_color_to_depth_is_the_inverse_of_depth_to_color_and_both_at_once_is_refused(tmp_path):
    angle = np.deg2rad(3.0)
    c, s = float(np.cos(angle)), float(np.sin(angle))
    rotation = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    forward = {"rotation": rotation, "translation": [0.052, 0.001, -0.002]}
    depth = {"width": 320, "height": 240, "fx": 300.0, "fy": 300.0, "cx": 159.5, "cy": 119.5}

    def source(name, **extr):
        folder = tmp_path / name
        write_camera(folder, depth=depth, **extr)
        cv2.imwrite(str(folder / "0_color.png"), fruit_image(640, 480))
        cv2.imwrite(str(folder / "0_depth.png"), np.full((240, 320), 900, np.uint16))
        return FolderSource(folder)

    given = source("d2c", depth_to_color=forward).depth_to_color
    inverse = given.inverse()
    other = source("c2d", color_to_depth={"rotation": inverse.rotation.tolist(),
                                          "translation": inverse.translation.tolist()})
    np.testing.assert_allclose(other.depth_to_color.rotation, given.rotation, atol=1e-12)
    np.testing.assert_allclose(other.depth_to_color.translation, [0.052, 0.001, -0.002], atol=1e-12)
    np.testing.assert_array_equal(other.read(0).depth, source("d2c2", depth_to_color=forward).read(0).depth)
    with pytest.raises(SourceError, match="give depth_to_color or color_to_depth, not both"):
        source("both", depth_to_color=forward, color_to_depth=forward)


# ------------------------------------------------------------------ profile paths


LABELS_PROFILE = """\
detector:
  name: labels
  options:
    path: {path}
sampler:
  name: known-size
sizer:
  name: bbox-thin-lens
"""


def test_profile_paths_are_taken_from_the_profile_folder_with_home_and_variables_expanded(tmp_path, monkeypatch):
    folder = tmp_path / "profiles"
    (folder / "labels").mkdir(parents=True)
    (folder / "labels" / "classes.txt").write_text("fruit\n")
    (folder / "labels" / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    relative = folder / "relative.yaml"
    relative.write_text(LABELS_PROFILE.format(path="labels"))
    detector, _, _ = profiles.build_plugins(profiles.load(str(relative))[0])
    assert detector.config.path == folder / "labels"
    monkeypatch.setenv("FS_TEST_DATA", str(tmp_path))
    variables = folder / "variables.yaml"
    variables.write_text(LABELS_PROFILE.format(path="${FS_TEST_DATA}/profiles/../profiles/labels"))
    detector, _, _ = profiles.build_plugins(profiles.load(str(variables))[0])
    assert detector.config.path == folder / "labels"
    missing = folder / "missing.yaml"
    missing.write_text(LABELS_PROFILE.format(path="../data/labels"))
    with pytest.raises(ConfigError) as err:
        profiles.build_plugins(profiles.load(str(missing))[0])
    message = str(err.value)
    assert message == (
        f"detector.options.path: file not found: ../data/labels (resolved to {tmp_path / 'data' / 'labels'}; "
        f"a relative path is taken from the profile's folder {folder})"
    )


def test_a_builtin_profile_finds_its_model_from_any_folder(tmp_path, monkeypatch, shared_data):
    monkeypatch.chdir(tmp_path)
    profiles.check("apple-d435-yolox")
    detector, _, _ = profiles.build_plugins(profiles.load("apple-d435-yolox")[0])
    assert detector.config.model == (shared_data / "models" / "yolox_nano" / "yolox_nano.onnx").resolve()
