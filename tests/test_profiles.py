"""Where profiles come from (env path, ./profiles, installed packages) and `fieldsize profiles list|check`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fieldsize import profile, profile_files
from fieldsize.cli.app import app
from fieldsize.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
GOOD = "detector: {name: color}\nsampler: {name: kmeans-planar}\nsizer: {name: depth-contour}\n"
runner = CliRunner()


def third_party(root: Path) -> Path:
    """A distribution 'acme-profiles' that contributes profiles the way a real one would, plus a broken entry."""
    package = root / "acme_profiles"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "orchard.yaml").write_text("description: acme orchard\n" + GOOD)
    (package / "tomato-d435.yaml").write_text("description: acme's tomato\n" + GOOD)
    info = root / "acme_profiles-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-profiles\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[fieldsize.profiles]\nacme = acme_profiles\nbroken = no_such_package_for_fieldsize\n"
    )
    return root


@pytest.fixture
def outside(tmp_path, monkeypatch):
    """Run from a folder outside the checkout, with no ./profiles and no $FIELDSIZE_PROFILE_PATH."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.delenv(profile_files.PROFILE_PATH_ENV, raising=False)
    return cwd


def test_builtin_profiles_come_from_the_installed_package(outside):
    dirs = profile_files.search_dirs()
    builtin = [d for d in dirs if d.origin.startswith("fieldsize ")]
    assert len(builtin) == 1 and builtin[0].error is None
    assert builtin[0].path is not None and (builtin[0].path / "tomato-d435.yaml").is_file()
    found = profile_files.available()
    assert {"tomato-d435", "tomato-d435-seed000", "mango-kinect2", "apple-d435-yolox", "apple-orchard"} <= set(found)
    for name in found:
        profile.load(name)  # every built-in profile keeps its shape


def test_the_checkout_profiles_folder_is_reported_as_the_package(monkeypatch):
    monkeypatch.chdir(REPO)
    monkeypatch.delenv(profile_files.PROFILE_PATH_ENV, raising=False)
    origins = {f.name: f.origin for f in profile_files.profile_files()}
    assert origins["tomato-d435"].startswith("fieldsize ")
    assert (REPO / "profiles" / "tomato-d435.yaml").is_file()  # the spec's top-level folder still holds them


def test_precedence_env_then_current_folder_then_packages(outside, tmp_path, monkeypatch):
    env_a, env_b = tmp_path / "a", tmp_path / "b"
    for d in (env_a, env_b, outside / "profiles"):
        d.mkdir()
    (env_a / "tomato-d435.yaml").write_text("description: from a\n" + GOOD)
    (env_b / "tomato-d435.yaml").write_text("description: from b\n" + GOOD)
    (env_b / "only-b.yaml").write_text(GOOD)
    (outside / "profiles" / "only-b.yaml").write_text(GOOD)
    (outside / "profiles" / "here.yaml").write_text(GOOD)
    monkeypatch.setenv(profile_files.PROFILE_PATH_ENV, os.pathsep.join([str(env_a), str(env_b)]))
    found = profile_files.available()
    assert found["tomato-d435"] == env_a / "tomato-d435.yaml"
    assert found["only-b"] == env_b / "only-b.yaml"
    assert found["here"] == outside / "profiles" / "here.yaml"
    files = profile_files.profile_files()
    shadowed = [(f.name, f.origin) for f in files if f.shadowed]
    assert ("tomato-d435", "$FIELDSIZE_PROFILE_PATH") in shadowed
    assert ("only-b", "./profiles") in shadowed
    assert any(name == "tomato-d435" and origin.startswith("fieldsize ") for name, origin in shadowed)


def test_a_third_party_package_adds_profiles_but_never_replaces_a_builtin(outside, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(third_party(tmp_path / "site")))
    dirs = profile_files.search_dirs()
    acme = [d for d in dirs if d.origin == "acme-profiles 1.0"]
    assert [d.error is None for d in acme].count(True) == 1
    broken = [d for d in acme if d.error]
    assert len(broken) == 1 and "no_such_package_for_fieldsize" in broken[0].error
    assert dirs.index(next(d for d in dirs if d.origin.startswith("fieldsize "))) < dirs.index(acme[0])
    found = profile_files.available()
    assert found["orchard"].parent.name == "acme_profiles"
    assert found["tomato-d435"].parent.name == "profiles"  # the built-in package comes first
    assert profile.load("orchard")[0].description == "acme orchard"


def test_check_loads_every_plugin_and_names_the_failing_option(outside, tmp_path):
    prof, path = profile.check("tomato-d435")
    assert prof.name == "tomato-d435" and path.name == "tomato-d435.yaml"
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("kmeans-planar}", "kmeans-planar, options: {k: 0}}"))
    with pytest.raises(ConfigError, match=r"bad\.yaml: sampler\.options\.k: "):
        profile.check(str(bad))


def test_cli_check_prints_one_line(outside, tmp_path):
    ok = runner.invoke(app, ["profiles", "check", "tomato-d435"])
    assert ok.exit_code == 0, ok.output
    assert ok.output.startswith("ok: tomato-d435 (") and len(ok.output.strip().splitlines()) == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("depth-contour}", "depth-contour, options: {colour: red}}"))
    for args, fragment in (
        ([str(bad)], "sizer.options.colour: unknown option"),
        (["no-such-profile"], "unknown profile 'no-such-profile'"),
        ([str(tmp_path / "missing.yaml")], "profile file not found"),
    ):
        result = runner.invoke(app, ["profiles", "check", *args])
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert result.exit_code == 1 and len(lines) == 1, result.output
        assert lines[0].startswith("error: ") and fragment in lines[0], result.output


def test_cli_list_shows_name_description_origin_and_file(outside, tmp_path):
    site = third_party(tmp_path / "site")
    env = tmp_path / "env"
    env.mkdir()
    (env / "mine.yaml").write_text("description: my own\n" + GOOD)
    (env / "broken.yaml").write_text("detector: [")
    environ = {**os.environ, "COLUMNS": "400", "PYTHONPATH": str(site), profile_files.PROFILE_PATH_ENV: str(env)}
    result = subprocess.run([sys.executable, "-m", "fieldsize.cli.app", "profiles", "list"], cwd=outside,
                            env=environ, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    rows = {line.split("│")[1].strip(): line for line in result.stdout.splitlines() if line.count("│") == 5}
    assert "my own" in rows["mine"] and "$FIELDSIZE_PROFILE_PATH" in rows["mine"]
    assert str(env / "mine.yaml") in rows["mine"]
    assert "invalid: " in rows["broken"] and "malformed YAML" in rows["broken"]
    assert "fieldsize " in rows["tomato-d435"] and "tomato-d435.yaml" in rows["tomato-d435"]
    assert "acme-profiles 1.0" in rows["orchard"] and "acme orchard" in rows["orchard"]
    assert "acme-profiles 1.0" in rows["tomato-d435 (shadowed)"]
    assert "broken profile package" in result.stdout and "no_such_package_for_fieldsize" in result.stdout
