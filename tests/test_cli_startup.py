"""`fieldsize --help` and `--version` start without the heavy stack: the command modules import it in
their bodies. A behavioural check on what is imported, not a timing."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("cv2", "scipy", "rerun", "pyrealsense2", "onnxruntime", "sklearn", "matplotlib")


def imported_modules(code: str) -> set[str]:
    result = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    # stderr lines: "import time: SELF | CUMULATIVE | <indent>module"
    return {line.rsplit("|", 1)[1].strip() for line in result.stderr.splitlines() if line.startswith("import time:")}


def test_importing_the_cli_loads_no_heavy_module():
    modules = imported_modules("import fieldsize.cli.app")
    assert "fieldsize.cli.app" in modules
    loaded = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert not loaded, f"importing fieldsize.cli.app loads {loaded}"


def test_the_default_profile_name_needs_no_heavy_module():
    modules = imported_modules("from fieldsize.profile_files import DEFAULT_PROFILE, available; available()")
    assert not [m for m in modules if m.split(".")[0] in HEAVY + ("numpy", "pydantic", "yaml")]


def test_a_missing_input_is_told_before_the_survey_stack_is_imported(tmp_path):
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from fieldsize.cli.app import app\n"
        f"result = CliRunner().invoke(app, ['survey', {str(tmp_path / 'nosuch.db3')!r}])\n"
        "assert result.exit_code == 1 and 'input not found' in result.output, result.output\n"
    )
    modules = imported_modules(code)
    assert "fieldsize.sources.resolve" in modules
    loaded = sorted(m for m in modules if m.split(".")[0] in ("scipy", "rerun", "pyrealsense2", "onnxruntime",
                                                               "cv2", "numpy", "yaml")
                    or m in ("fieldsize.survey", "fieldsize.fusion"))
    assert not loaded, f"surveying a missing input loads {loaded}"
