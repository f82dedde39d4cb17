import sys
import textwrap

import pytest

from fieldsize import profile, registry
from fieldsize.errors import ConfigError, PluginError


@pytest.fixture
def fake_plugins(tmp_path, monkeypatch):
    """A third-party distribution on sys.path with one good and one broken sampler (npe2's test trick)."""
    (tmp_path / "fake_fruit_plugins.py").write_text(
        textwrap.dedent(
            """
            from pydantic import BaseModel, ConfigDict, Field
            from fieldsize.types import DepthSamples

            class Constant:
                class Config(BaseModel):
                    model_config = ConfigDict(extra="forbid")
                    depth_mm: float = Field(500.0, gt=0, description="depth to report")

                def __init__(self, config):
                    self.config = config

                def sample(self, frame, detections):
                    n = len(detections)
                    return DepthSamples([self.config.depth_mm] * n, [1.0] * n, detections.center)
            """
        )
    )
    dist = tmp_path / "fake_fruit_plugins-1.2.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-fruit-plugins\nVersion: 1.2.3\n")
    (dist / "entry_points.txt").write_text(
        "[fieldsize.samplers]\n"
        "constant = fake_fruit_plugins:Constant\n"
        "broken = no_such_module_anywhere:Thing\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("fake_fruit_plugins", None)


def test_builtin_plugins_are_found_through_entry_points():
    assert {"center-point", "bbox-median", "kmeans-planar"} <= set(registry.names("samplers"))
    assert {"bbox-thin-lens", "depth-contour"} <= set(registry.names("sizers"))
    assert "color" in registry.names("detectors")
    info = registry.load_class("samplers", "kmeans-planar")
    assert info.distribution == "fieldsize" and info.ok


def test_third_party_plugin_loads_and_broken_one_is_reported(fake_plugins):
    plugin = registry.load("samplers", "constant", {"depth_mm": 321.0})
    assert plugin.config.depth_mm == 321.0 and plugin.plugin_version == "1.2.3"
    found = {(p.kind, p.name): p for p in registry.discover(["samplers"])}
    assert found[("samplers", "constant")].ok
    broken = found[("samplers", "broken")]
    assert not broken.ok and "no_such_module_anywhere" in broken.error
    assert found[("samplers", "kmeans-planar")].ok  # one broken plugin does not hide the others
    with pytest.raises(PluginError, match="failed to load: ModuleNotFoundError"):
        registry.load("samplers", "broken")


def test_unknown_plugin_lists_installed_ones():
    with pytest.raises(PluginError) as info:
        registry.load("samplers", "laser-tape")
    message = str(info.value)
    assert message.startswith("unknown sampler 'laser-tape'; installed samplers: ")
    assert "kmeans-planar" in message and "center-point" in message


def test_bad_option_names_its_profile_path(fake_plugins):
    with pytest.raises(ConfigError, match=r"^sampler\.options\.depth_mm: Input should be greater than 0"):
        registry.load("samplers", "constant", {"depth_mm": -1}, "sampler.options")
    with pytest.raises(ConfigError, match=r"^sampler\.options\.colour: unknown option"):
        registry.load("samplers", "constant", {"colour": "red"}, "sampler.options")


GOOD = """
name: test
detector: {name: color}
sampler: {name: kmeans-planar, options: {k: 4}}
sizer: {name: depth-contour}
"""


def test_profile_two_phase_validation(tmp_path):
    p = profile.parse(GOOD)
    detector, sampler, sizer = profile.build_plugins(p)
    assert sampler.config.k == 4 and profile.resolved_options(sampler)["k"] == 4
    bad = profile.parse(GOOD.replace("k: 4", "k: 0"))
    with pytest.raises(ConfigError, match=r"^sampler\.options\.k: "):
        profile.build_plugins(bad)


@pytest.mark.parametrize(
    "text, message",
    [
        ("detector: [unclosed", "malformed YAML at line 1"),
        ("- just\n- a list\n", "a profile must be a YAML mapping"),
        (GOOD.replace("sizer: {name: depth-contour}", ""), "sizer: Field required"),
        (GOOD + "colour: red\n", "colour: unknown option"),
    ],
)
def test_profile_shape_errors(text, message):
    with pytest.raises(ConfigError, match=message):
        profile.parse(text, source="x.yaml")


def test_profiles_found_by_name_and_path(tmp_path):
    assert {"tomato-d435"} <= set(profile.available())
    p, path = profile.load("tomato-d435")
    assert p.name == "tomato-d435" and path.name == "tomato-d435.yaml"
    f = tmp_path / "mine.yaml"
    f.write_text(GOOD)
    assert profile.load(str(f))[0].name == "test"
    with pytest.raises(ConfigError, match="unknown profile 'nope'; available: .*tomato-d435"):
        profile.load("nope")
    with pytest.raises(ConfigError, match="profile file not found"):
        profile.load(str(tmp_path / "missing.yaml"))


def _fake_distribution(folder, name: str, entry_points: str) -> None:
    dist = folder / f"{name.replace('-', '_')}-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(entry_points)


def test_a_name_two_packages_register_is_reported_and_chosen_the_same_way_every_time(tmp_path, monkeypatch, caplog):
    (tmp_path / "clashing_samplers.py").write_text(textwrap.dedent(
        """
        from pydantic import BaseModel

        class Impostor:
            Config = BaseModel

            def __init__(self, config):
                pass

            def sample(self, frame, detections):
                raise AssertionError("the built-in bbox-median must win")
        """
    ))
    # both third-party packages claim the built-in name, and one more name between themselves
    _fake_distribution(tmp_path, "zeta-samplers", "[fieldsize.samplers]\nbbox-median = clashing_samplers:Impostor\n"
                       "shared = clashing_samplers:Impostor\n")
    _fake_distribution(tmp_path, "alpha-samplers", "[fieldsize.samplers]\nbbox-median = clashing_samplers:Impostor\n"
                       "shared = clashing_samplers:Impostor\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    clashes = {c.name: c for c in registry.clashes("samplers")}
    assert set(clashes) == {"bbox-median", "shared"}
    assert clashes["bbox-median"].chosen.startswith("fieldsize (fieldsize_builtin.")
    assert [i.split()[0] for i in clashes["bbox-median"].ignored] == ["alpha-samplers", "zeta-samplers"]
    assert clashes["shared"].chosen.startswith("alpha-samplers")
    assert "is registered by more than one package" in str(clashes["shared"])
    with caplog.at_level("WARNING", logger="fieldsize"):
        info = registry.load_class("samplers", "bbox-median")
    assert info.distribution == "fieldsize" and "bbox-median" in caplog.text
    assert registry.load_class("samplers", "shared").distribution == "alpha-samplers"
    sys.modules.pop("clashing_samplers", None)


def test_plugins_list_names_a_clash(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from fieldsize.cli.app import app

    _fake_distribution(tmp_path, "other-trackers", "[fieldsize.trackers]\nnone = fieldsize_builtin.trackers.none:NoTracking\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    result = CliRunner().invoke(app, ["plugins", "list"], env={"COLUMNS": "300"})
    assert result.exit_code == 0
    assert "name clash" in result.output and "other-trackers" in result.output
