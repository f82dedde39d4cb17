"""Issue 11: the README's examples all run as written. Every `fieldsize ...` command in README.md's shell
code blocks is run, in README order, in one working folder (so that a file one command writes, such as
`synth wall --out wall.db3`, is there for the next), through the CLI in a subprocess with its own HOME.

Not run here: the Quick start's `bash scripts/setup.sh` (it installs system packages and makes the
virtual environment this test runs in) and `.venv/bin/python -m pytest` (the suite this test belongs
to); they sit in the Quick start table, not in a code block, and `test_quick_start_commands` checks them
against `.ci/run` instead. Commands that cannot run here are skipped with their reason (SKIP); a long
benchmark runs with a smaller workload through its own flags (REDUCED); a placeholder for the user's own
files is replaced by third-party data from ../shared/data where that holds such files (STAND_INS)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
SHARED_DATA = REPO.parent / "shared" / "data"

SHELL_BLOCKS = {"", "bash", "sh", "shell", "console"}
CLI = ("fieldsize", ".venv/bin/fieldsize")

# Commands that cannot run on a test machine, by the command as the README writes it (comment stripped).
SKIP = {
    "fieldsize survey live --profile tomato-d435 --out runs/live": "needs a connected D4xx camera",
    "fieldsize record --out row3.db3 --seconds 60": "needs a connected D4xx camera",
    "fieldsize calibrate on-chip": "needs a connected D4xx camera",
    "fieldsize review runs/row1": "opens the Rerun viewer, a desktop window",
    "fieldsize bench memory INPUT --write docs/benchmarks/memory.md":
        "surveys a 3000-frame recording twice in fresh processes (tests/test_rerun_memory.py checks the sink's part)",
    "fieldsize bench signals --write docs/benchmarks/signals.md":
        "ten signalled surveys of a 600-frame recording (tests/test_bench_signals.py runs three trials)",
    "fieldsize export runs/tree7 --out trays.csv --scheme trays-7kg":
        "needs mangoes in the user's own Kinect v2 folder: the stand-in frame (a TUM office scene) has no sized "
        "fruit to grade by mass",
}

# Long jobs ("long benchmark; run by hand" at full size): the README's command plus these flags, so that
# every option the README names is still parsed and used, on a smaller workload. A later value of a
# single-valued option replaces the README's; the list options added here (--seed, --scenario, --method)
# are ones the README's command does not give.
REDUCED = {
    "fieldsize bench speed --write docs/benchmarks/speed.md": ["--frames", "10"],
    "fieldsize bench accuracy --write docs/benchmarks/accuracy.md":
        ["--scenario", "lab", "--frames", "2", "--method", "spheroid-cap+surface-corrected",
         "--method", "center-point+bbox-thin-lens"],
    "fieldsize bench counting --write docs/benchmarks/counting.md": ["--seed", "0", "--frames", "10"],
    "fieldsize bench export --out docs/benchmarks/export.csv --write docs/benchmarks/export.md":
        ["--seed", "1", "--frames", "10"],
    "fieldsize bench counting --random 5 --seed 0 --frames 60 --write docs/benchmarks/counting-random.md":
        ["--random", "1", "--frames", "10", "--random-frames", "3"],
    "fieldsize bench counting --random 5 --random-start 100 --write docs/benchmarks/counting-random-100.md":
        ["--random", "1", "--random-frames", "3"],
    "fieldsize bench counting --random 10 --random-start 200 --write docs/benchmarks/counting-random-200.md":
        ["--random", "1", "--random-frames", "3"],
    "fieldsize bench onnx MODELS --photos PHOTOS --write docs/benchmarks/onnx.md": ["--repeats", "1"],
    "fieldsize bench recording --write docs/benchmarks/recording.md": ["--frames", "10"],
    # Serves until interrupted; --seconds stops it.
    "fieldsize review runs/row1 --web": ["--seconds", "1"],
}


def _tum_kinect_folder(work: Path) -> str:
    """A folder of frames as docs/folder-input.md describes it: the TUM Kinect v1 frame and its camera.yaml."""
    folder = work / "kinect_folder"
    folder.mkdir(exist_ok=True)
    for name in ("TUM_color.png", "TUM_depth.png"):
        (folder / name).write_bytes((SHARED_DATA / "rgbd" / "tum_kinect1" / name).read_bytes())
    (folder / "camera.yaml").write_text(
        "color: {width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5}\n"
        "depth_scale: 0.0002\ndepth_registered: true\n", encoding="utf-8")
    return "kinect_folder/"


def _labelled_photos(work: Path) -> str:
    return str(SHARED_DATA / "images" / "apples_labelled")


def _onnx_models(work: Path) -> str:
    return str(SHARED_DATA / "models" / "yolox_nano")


# Placeholders for the user's own files: the argument, and what stands in for it (made in the working folder).
STAND_INS = {
    "kinect_folder/": _tum_kinect_folder,
    "PHOTOS": _labelled_photos,
    "MODELS": _onnx_models,
}


def shell_blocks(markdown: str) -> list[tuple[int, str]]:
    """(line number, text) of every fenced code block whose info string names a shell, or none."""
    blocks: list[tuple[int, str]] = []
    fence: str | None = None
    start, lines = 0, []
    for number, line in enumerate(markdown.splitlines(), 1):
        stripped = line.strip()
        if fence is None:
            match = re.match(r"^(`{3,}|~{3,})\s*([\w+-]*)", stripped)
            if match:
                fence, info, start, lines = match.group(1), match.group(2).lower(), number + 1, []
        elif stripped.startswith(fence) and not stripped.strip(fence[0]):
            if info in SHELL_BLOCKS:
                blocks.append((start, "\n".join(lines)))
            fence = None
        else:
            lines.append(line)
    return blocks


def readme_commands(markdown: str) -> list[tuple[int, list[str]]]:
    """(README line, argv) of every fieldsize command: prompts and `# comments` stripped, `\\` lines joined."""
    commands: list[tuple[int, list[str]]] = []
    for start, text in shell_blocks(markdown):
        pending, first = "", start
        for offset, raw in enumerate(text.splitlines()):
            line = raw.strip()
            if not pending:
                first = start + offset
                line = re.sub(r"^\$\s+", "", line)  # a `$ ` prompt
            if line.endswith("\\"):
                pending += line[:-1] + " "
                continue
            line, pending = pending + line, ""
            argv = shlex.split(line, comments=True)
            if argv and argv[0] in CLI:
                commands.append((first, ["fieldsize", *argv[1:]]))
    return commands


def profile_block(markdown: str) -> str:
    """The README's example profile (the yaml block beginning `name:`), which it tells you to save as my-row.yaml."""
    match = re.search(r"```yaml\n(name: .*?)```", markdown, re.S)
    assert match, "README.md has no example profile"
    return match.group(1)


MARKDOWN = README.read_text(encoding="utf-8")
COMMANDS = readme_commands(MARKDOWN)


def test_the_readme_has_the_commands_this_test_expects() -> None:
    written = {shlex.join(argv) for _, argv in COMMANDS}
    assert len(COMMANDS) >= 30, COMMANDS
    # Every skip and reduction names a command the README still has (none left behind by an edit).
    assert not set(SKIP) - written, set(SKIP) - written
    assert not set(REDUCED) - written, set(REDUCED) - written
    assert ["fieldsize", "profiles", "check", "my-row.yaml"] in [argv for _, argv in COMMANDS]


def test_quick_start_commands() -> None:
    """The Quick start's three commands: set-up, the main job (no argument), the tests as .ci/run runs them."""
    table = MARKDOWN.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    cells = re.findall(r"\|\s*`([^`]+)`\s*\|\s*$", table, re.M)
    assert cells == ["bash scripts/setup.sh", ".venv/bin/fieldsize survey", ".venv/bin/python -m pytest"], cells
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
          if line.strip() and not line.lstrip().startswith("#")]
    assert "bash scripts/setup.sh" in ci and ".venv/bin/python -m pytest" in ci, ci
    assert (REPO / "scripts" / "setup.sh").is_file()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("readme")
    (work / "my-row.yaml").write_text(profile_block(MARKDOWN), encoding="utf-8")
    return work


@pytest.fixture(scope="module")
def readme_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    home = tmp_path_factory.mktemp("readme-home")
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIELDSIZE_")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), COLUMNS="120", NO_COLOR="1")
    return env


@pytest.mark.slow
@pytest.mark.parametrize(("line", "argv"), COMMANDS, ids=[f"L{line}:{' '.join(argv[1:3])}" for line, argv in COMMANDS])
def test_readme_command_runs(line: int, argv: list[str], workdir: Path, readme_env: dict[str, str]) -> None:
    command = shlex.join(argv)
    if command in SKIP:
        pytest.skip(f"README line {line}: {SKIP[command]}")
    args = list(argv[1:])
    for placeholder, make in STAND_INS.items():
        if placeholder in args:
            if not SHARED_DATA.is_dir():
                pytest.skip(f"README line {line}: {placeholder} is the user's own data; its stand-in needs "
                            f"{SHARED_DATA} (see shared/data/PROVENANCE.md)")
            args[args.index(placeholder)] = make(workdir)
    args += REDUCED.get(command, [])
    runner = "import sys; from fieldsize.cli.app import main; sys.argv[0] = 'fieldsize'; sys.exit(main())"
    began = time.monotonic()
    done = subprocess.run([sys.executable, "-c", runner, *args], cwd=workdir, env=readme_env, capture_output=True,
                          text=True, timeout=600)
    took = time.monotonic() - began
    assert done.returncode == 0, (f"README line {line}: `{command}` exited {done.returncode} after {took:.0f} s\n"
                                  f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
