"""A wheel built from the checkout, installed in a fresh venv and run outside the checkout, carries the
built-in profiles and surveys with the default one.

The new venv gets the dependencies without network through a .pth file listing this interpreter's
site-packages. Plain path lines in a .pth do not run the editable install's finder, and the new venv's
own site-packages comes first on sys.path, so both `import fieldsize` and importlib.metadata (which keeps
the first distribution of a name) find the wheel's; the test checks that too.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
# Build outputs and local state that must not travel into the copy the wheel is built from.
NOT_SOURCE = (".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", "runs", "fieldsize-runs",
              "*.rrd", "*.db3", "*.bag")


def run(args: list[str | Path], cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess:
    result = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{args} failed:\n{result.stdout}\n{result.stderr}"
    return result


def build_wheel(tmp: Path) -> Path:
    for tool in ("setuptools", "wheel"):
        if importlib.util.find_spec(tool) is None:
            pytest.skip(f"{tool} is not installed: no wheel is built without build isolation (pip install '.[test]')")
    # A copy, so that the build's build/ and fieldsize.egg-info do not land in a checkout others work in (an
    # egg-info left at the root goes stale and shadows the editable install's metadata for `python -c`).
    source = tmp / "source"
    shutil.copytree(REPO, source, symlinks=True, ignore=shutil.ignore_patterns(*NOT_SOURCE))
    out = tmp / "wheels"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", out, source],
        cwd=tmp, env=dict(os.environ))
    (wheel,) = out.glob("fieldsize-*.whl")
    return wheel


def make_venv(tmp: Path, wheel: Path) -> Path:
    venv = tmp / "venv"
    made = subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot create a venv: {made.stderr.strip()}")
    python = venv / "bin" / "python"
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
        cwd=tmp, env=dict(os.environ))
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp,
                    dict(os.environ)).stdout.strip())
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "zz_fieldsize_test_deps.pth").write_text("".join(f"{p}\n" for p in sorted(ours)))
    return venv


def test_installed_wheel_lists_profiles_and_surveys_outside_the_checkout(tmp_path):
    wheel = build_wheel(tmp_path)
    names = zipfile.ZipFile(wheel).namelist()
    assert "fieldsize_builtin/profiles/tomato-d435.yaml" in names, names

    venv = make_venv(tmp_path, wheel)
    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir()
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FIELDSIZE_PROFILE_PATH", "VIRTUAL_ENV")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), COLUMNS="400")
    bin_dir = venv / "bin"

    where = json.loads(run([bin_dir / "python", "-c", (
        "import json, fieldsize, fieldsize_builtin.profiles as p, importlib.metadata as m;"
        "eps = m.entry_points(group='fieldsize.profiles');"
        "print(json.dumps({'module': fieldsize.__file__, 'profiles': p.__file__,"
        " 'dist': str(m.distribution('fieldsize').locate_file('')),"
        " 'eps': [str(ep.dist.locate_file('')) for ep in eps]}))")], work, env).stdout)
    site = str(venv / "lib")
    assert where["module"].startswith(site) and where["profiles"].startswith(site), where
    assert where["dist"].startswith(site) and where["eps"] and all(e.startswith(site) for e in where["eps"]), where
    assert str(REPO) not in json.dumps(where)

    listed = run([bin_dir / "fieldsize", "profiles", "list"], work, env).stdout
    row = next(line for line in listed.splitlines() if [c.strip() for c in line.split("│")[1:2]] == ["tomato-d435"])
    assert "fieldsize " in row and site in row, listed

    recording = work / "rec" / "lab.db3"
    run([bin_dir / "fieldsize", "synth", "lab", "--out", recording, "--frames", "10"], work, env)
    out = work / "run"
    run([bin_dir / "fieldsize", "survey", recording, "--out", out, "--quiet"], work, env)
    assert (out / "detections.csv").read_text().count("\n") > 1
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["frames"] == 10
    assert manifest["profile_path"].startswith(site), manifest["profile_path"]
