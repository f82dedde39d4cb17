"""Sources as plugins: every input is resolved by asking the installed sources (`fieldsize.sources`
entry points) which accepts it; a third-party source joins in through its distribution's metadata."""

import logging
import sys
import textwrap

import cv2
import numpy as np
import pytest
import yaml

from fieldsize import registry
from fieldsize.calibrate.recording import _replayable_inputs
from fieldsize.errors import ConfigError, SourceError
from fieldsize.sources import FolderSource, LiveSource, RecordingSource, find_source, open_source, resolve_source

BUILTIN_EXPECTED = (
    "a folder of frames with camera.yaml or a PNG/JPEG image, 'live' for a connected RealSense camera, "
    "or a RealSense recording (.db3 or .bag)"
)


def camera_folder(folder):
    """A one-frame folder input: 8x6 colour, depth registered to it."""
    folder.mkdir(parents=True)
    camera = {"color": {"width": 8, "height": 6, "fx": 10.0, "fy": 10.0, "cx": 3.5, "cy": 2.5}}
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera))
    cv2.imwrite(str(folder / "0_color.png"), np.zeros((6, 8, 3), np.uint8))
    cv2.imwrite(str(folder / "0_depth.png"), np.full((6, 8), 1000, np.uint16))
    return folder


@pytest.fixture
def recording_file(tmp_path):
    """A file that resolution takes for a recording: sources look at the name, they open nothing."""
    path = tmp_path / "row1.db3"
    path.write_bytes(b"\x00" * 16)
    return path


@pytest.fixture
def fake_sources(tmp_path, monkeypatch):
    """A third-party distribution on sys.path with a working source, a source that cannot be imported and
    one whose `accepts` raises (the registry tests' trick)."""
    (tmp_path / "fake_camera_sources.py").write_text(
        textwrap.dedent(
            """
            from pathlib import Path

            import numpy as np
            from pydantic import Field

            from fieldsize.sources.base import Source, SourceOptions
            from fieldsize.types import CameraIntrinsics, Frame

            class ThermalFile(Source):
                \"\"\"Frames from a .thermal file that holds its frame count.\"\"\"

                kind = "thermal-file"
                accepts_description = "a thermal camera file (.thermal)"
                replayable = True

                class Config(SourceOptions):
                    depth_mm: int = Field(500, gt=0, description="depth to give every pixel")

                @classmethod
                def accepts(cls, spec):
                    return spec.endswith(".thermal") and Path(spec).is_file()

                @classmethod
                def from_spec(cls, spec, config):
                    return cls(Path(spec), config.depth_mm)

                def __init__(self, path, depth_mm):
                    super().__init__()
                    self.count = int(path.read_text())
                    self.depth_mm = depth_mm

                def frames(self):
                    intr = CameraIntrinsics(4, 3, 5.0, 5.0, 1.5, 1.0)
                    for i in range(self.count):
                        depth = np.full((3, 4), self.depth_mm, np.uint16)
                        yield Frame(i, i / 10, np.zeros((3, 4, 3), np.uint8), depth, 0.001, intr)

            class Moody(Source):
                accepts_description = "anything, some days"
                replayable = False

                @classmethod
                def accepts(cls, spec):
                    raise RuntimeError("not today")

                @classmethod
                def from_spec(cls, spec, config):
                    return cls()
            """
        )
    )
    dist = tmp_path / "fake_camera_sources-0.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-camera-sources\nVersion: 0.3\n")
    (dist / "entry_points.txt").write_text(
        "[fieldsize.sources]\n"
        "thermal-file = fake_camera_sources:ThermalFile\n"
        "broken-camera = no_such_camera_module:Camera\n"
        "moody = fake_camera_sources:Moody\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("fake_camera_sources", None)


def test_builtin_sources_are_registered_like_third_party_ones():
    assert {"folder", "realsense-live", "realsense-recording"} <= set(registry.names("sources"))
    found = {p.name: p for p in registry.discover(["sources"])}
    assert found["realsense-recording"].ok and found["realsense-recording"].distribution == "fieldsize"


def test_importing_the_sources_package_imports_no_source_module():
    import subprocess

    code = ("import sys, fieldsize.sources, fieldsize.protocols; "
            "print(sorted(m for m in ('cv2', 'pyrealsense2', 'fieldsize.sources.realsense', "
            "'fieldsize.sources.folder') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_each_builtin_input_resolves_to_its_source(tmp_path, recording_file):
    folder = camera_folder(tmp_path / "kinect")
    assert resolve_source("live") is LiveSource
    assert resolve_source(str(recording_file)) is RecordingSource
    assert resolve_source(str(folder)) is FolderSource
    assert isinstance(open_source("live"), LiveSource)  # nothing is opened until it is entered
    assert isinstance(open_source(str(recording_file)), RecordingSource)
    with open_source(str(folder)) as source:
        assert isinstance(source, FolderSource) and len(list(source)) == 1


def test_options_are_checked_against_the_source_config():
    source = open_source("live", serial="123", fps=15)
    assert (source.serial, source.fps, source.width) == ("123", 15, 640)
    with pytest.raises(ConfigError, match=r"^source\.options\.fsp: unknown option"):
        open_source("live", fsp=15)
    with pytest.raises(ConfigError, match=r"^source\.options\.fps: Input should be greater than 0"):
        open_source("live", fps=0)


def test_an_input_no_source_accepts_lists_what_the_installed_sources_accept(tmp_path):
    video = tmp_path / "row1.mp4"
    video.write_bytes(b"\x00" * 10)
    with pytest.raises(SourceError) as info:
        open_source(str(video))
    assert str(info.value) == f"unsupported input '.mp4': {video} (expected {BUILTIN_EXPECTED})"
    with pytest.raises(SourceError) as info:
        resolve_source(str(tmp_path / "row9.db3"))
    assert str(info.value) == f"input not found: {tmp_path / 'row9.db3'} (expected {BUILTIN_EXPECTED})"
    plain = tmp_path / "photos"
    plain.mkdir()  # a folder without camera.yaml is no folder input
    with pytest.raises(SourceError, match=r"^unsupported input 'photos': .*folder of frames with camera\.yaml"):
        resolve_source(str(plain))
    assert find_source(str(plain)) is None


def test_a_third_party_source_is_picked_for_its_own_input(fake_sources):
    thermal = fake_sources / "row1.thermal"
    thermal.write_text("3")
    assert resolve_source(str(thermal)).__name__ == "ThermalFile"
    with open_source(str(thermal), depth_mm=700) as source:
        frames = list(source)
    assert len(frames) == 3 and frames[2].depth_mm()[0, 0] == pytest.approx(700)
    with pytest.raises(ConfigError, match=r"^source\.options\.depth_mm: Input should be greater than 0"):
        open_source(str(thermal), depth_mm=0)


def test_a_third_party_source_appears_in_what_is_accepted(fake_sources):
    with pytest.raises(SourceError) as info:
        open_source(str(fake_sources / "row1.mp4"))
    message = str(info.value)
    expected = ("a folder of frames with camera.yaml or a PNG/JPEG image, 'live' for a connected RealSense camera, "
                "a RealSense recording (.db3 or .bag), or a thermal camera file (.thermal); broken source plugins: ")
    assert message.startswith(f"input not found: {fake_sources / 'row1.mp4'} (expected {expected}")
    assert "anything, some days" not in message  # its accepts() failed: it is listed as broken instead


def test_broken_source_plugins_are_reported_and_the_others_still_resolve(fake_sources, recording_file, caplog):
    thermal = fake_sources / "row1.thermal"
    thermal.write_text("1")
    with caplog.at_level(logging.WARNING, logger="fieldsize"):
        assert resolve_source(str(thermal)).__name__ == "ThermalFile"  # broken-camera comes before it
    assert "source plugin 'broken-camera'" in caplog.text and "no_such_camera_module" in caplog.text
    assert resolve_source(str(recording_file)) is RecordingSource
    assert resolve_source("live") is LiveSource
    with pytest.raises(SourceError) as info:
        resolve_source(str(fake_sources / "row1.mp4"))
    message = str(info.value)
    assert "broken source plugins: " in message
    assert "'broken-camera'" in message and "failed to load: ModuleNotFoundError" in message
    assert "source plugin 'moody' failed on" in message and "RuntimeError: not today" in message
    listed = {p.name: p for p in registry.discover(["sources"])}
    assert not listed["broken-camera"].ok and listed["thermal-file"].ok


def test_only_replayable_inputs_are_logged_again(tmp_path, recording_file, fake_sources):
    folder = camera_folder(tmp_path / "kinect")
    image = tmp_path / "board.png"
    cv2.imwrite(str(image), np.zeros((6, 8, 3), np.uint8))
    thermal = fake_sources / "row1.thermal"
    thermal.write_text("1")
    inputs = ["live", str(recording_file), str(folder), str(image), str(thermal)]
    assert _replayable_inputs(inputs) == [str(recording_file), str(folder), str(thermal)]
