"""`fieldsize survey` with many inputs: a batch of run folders under --out, batch.json, --jobs, resume,
Dask (`--cluster`), and `fieldsize export BATCH_DIR`."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import assert_one_line_error
from fieldsize.batch.batch_file import RunEntry
from fieldsize.batch.inputs import expand_inputs, is_batch
from fieldsize.batch.plan import REFUSE, SKIP, SURVEY, choose_folders, plan_run
from fieldsize.cli.app import app

runner = CliRunner()
RESULTS = ("detections.csv", "fruits.csv")
GOOD = ("a", "b")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def batch_json(out: Path) -> dict:
    return json.loads((out / "batch.json").read_text())


def runs_by_name(out: Path) -> dict[str, dict]:
    return {run["name"]: run for run in batch_json(out)["runs"]}


@pytest.fixture(scope="module")
def season(tmp_path_factory, lab_recording):
    """A folder of three recordings (two good, one truncated) and single surveys of the good ones."""
    from fieldsize.synth import generate

    root = tmp_path_factory.mktemp("season")
    rows = root / "rows"
    rows.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(root / "home"))
        mp.setenv("XDG_CACHE_HOME", str(root / "home" / ".cache"))
        shutil.copy(lab_recording, rows / "a.db3")
        generate("lab", rows / "b.db3", frames=4, seed=5)
        data = lab_recording.read_bytes()
        (rows / "cut.db3").write_bytes(data[: len(data) // 2])
        for name in GOOD:
            result = invoke("survey", rows / f"{name}.db3", "--out", root / "single" / name, "--no-rerun", "--quiet")
            assert result.exit_code == 0, result.output
    return rows, root / "single"


def assert_same_results(batch_out: Path, single: Path) -> None:
    for name in GOOD:
        for file in RESULTS:
            assert (batch_out / name / file).read_bytes() == (single / name / file).read_bytes(), (name, file)


# ---------------------------------------------------------------- inputs, names, plans (no survey)


def test_inputs_folder_glob_and_list(tmp_path, lab_recording):
    rows = tmp_path / "rows"
    rows.mkdir()
    for name in ("r1.db3", "r2.db3"):
        shutil.copy(lab_recording, rows / name)
    (rows / "notes.md").write_text("not an input")
    listed = tmp_path / "rows.txt"
    listed.write_text("# the morning's rows\nrows/r2.db3\n\nrows/r1.db3  # again below\nrows/r1.db3\n")

    assert not is_batch([str(rows / "r1.db3")])  # one plain input: the one-run survey
    assert is_batch([str(rows)]) and is_batch([str(rows / "*.db3")]) and is_batch([f"@{listed}"])
    assert expand_inputs([str(rows)]) == [str(rows / "r1.db3"), str(rows / "r2.db3")]
    assert expand_inputs([str(rows / "*.db3")]) == [str(rows / "r1.db3"), str(rows / "r2.db3")]
    assert expand_inputs([f"@{listed}"]) == [str(rows / "r2.db3"), str(rows / "r1.db3")]  # in order, each once
    assert expand_inputs([str(listed)]) == expand_inputs([f"@{listed}"])


def test_run_folders_named_after_inputs_and_unique(tmp_path):
    out = tmp_path / "out"
    taken = out / "row"
    taken.mkdir(parents=True)  # a run of another input holds `row` already
    (taken / "manifest.json").write_text(json.dumps({"status": "complete", "input": {"path": "/elsewhere/row.db3"}}))
    inputs = ["x/row.db3", "y/row.db3", "z/row 7.db3"]
    assert [name for _, name in choose_folders(inputs, out, {})] == ["row-2", "row-3", "row_7"]
    earlier = {str(Path("y/row.db3").resolve()): {"name": "row-9"}}  # an earlier batch's folder is kept
    assert [name for _, name in choose_folders(inputs, out, earlier)] == ["row-2", "row-9", "row_7"]


def _complete_run(folder: Path, sha: str, profile: dict) -> None:
    import fieldsize

    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({
        "status": "complete", "input": {"path": "in.db3", "sha256": sha}, "profile": profile,
        "software": {"fieldsize": fieldsize.__version__}, "frames": 3, "detections": 5, "stats": {"fruits": 2},
    }))


def test_plan_skips_refuses_and_redoes(tmp_path):
    profile = {"name": "p", "detector": {"name": "color"}}
    hashed = []

    def hash_input(spec):
        hashed.append(spec)
        return {"sha256": "abc"}

    def plan(folder, prof=profile, redo=False):
        return plan_run("in.db3", folder, folder.name, prof, None, redo, None, hash_input)

    assert plan(tmp_path / "new").action == SURVEY and hashed == []  # nothing there: no hash needed
    _complete_run(tmp_path / "done", "abc", profile)
    skipped = plan(tmp_path / "done")
    assert skipped.action == SKIP and skipped.entry.status == "skipped" and skipped.entry.fruits == 2
    refused = plan(tmp_path / "done", prof={**profile, "name": "q"})
    assert refused.action == REFUSE and "profile" in refused.note and "--redo" in refused.note
    assert plan(tmp_path / "done", redo=True).action == SURVEY
    _complete_run(tmp_path / "changed", "def", profile)
    assert "input (sha256)" in plan(tmp_path / "changed").note
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "manifest.json").write_text(json.dumps({"status": "interrupted"}))
    redone = plan(tmp_path / "cut")
    assert redone.action == SURVEY and "interrupted" in redone.note
    assert hashed == ["in.db3"] * 3  # once per complete run compared; never with --redo nor for unfinished runs


def test_batch_refuses_overwrite_and_one_input_refuses_redo(tmp_path, lab_recording):
    assert_one_line_error(invoke("survey", lab_recording, lab_recording, "--overwrite", "-o", tmp_path / "o"),
                          "--overwrite is for one input", "--redo")
    assert_one_line_error(invoke("survey", lab_recording, "--redo", "-o", tmp_path / "o"), "--redo is for a batch")


def test_cluster_without_dask_says_how_to_install(tmp_path, lab_recording, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    result = invoke("survey", lab_recording, "--cluster", "tcp://127.0.0.1:1", "-o", tmp_path / "o")
    assert_one_line_error(result, "pip install 'fieldsize[cluster]'")
    assert not (tmp_path / "o").exists()


def test_batch_entry_ok():
    assert RunEntry("a", "a.db3", "o/a", status="skipped").ok
    assert not RunEntry("a", "a.db3", "o/a", status="interrupted").ok


# ---------------------------------------------------------------- batches that survey


@pytest.mark.slow
def test_batch_with_two_jobs_equals_single_surveys_and_resumes(season, tmp_path):
    rows, single = season
    out = tmp_path / "batch"
    result = invoke("survey", rows, "--out", out, "--jobs", "2", "--no-rerun", "--quiet")
    assert result.exit_code == 1, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("error: 1 of 3 runs did not complete (cut)"), result.output
    runs = runs_by_name(out)
    assert [runs[n]["status"] for n in ("a", "b", "cut")] == ["complete", "complete", "failed"]
    assert "truncated" in runs["cut"]["error"]
    assert runs["a"]["sha256"] == hashlib.sha256((rows / "a.db3").read_bytes()).hexdigest()
    assert batch_json(out)["status"] == "failed"
    assert_same_results(out, single)

    manifests = {n: (out / n / "manifest.json").read_bytes() for n in GOOD}
    again = invoke("survey", rows, "--out", out, "--jobs", "2", "--no-rerun", "--quiet")
    assert again.exit_code == 1, again.output
    runs = runs_by_name(out)
    assert [runs[n]["status"] for n in ("a", "b", "cut")] == ["skipped", "skipped", "failed"]
    assert {n: (out / n / "manifest.json").read_bytes() for n in GOOD} == manifests  # not surveyed again
    assert "2 skipped, 1 failed" in again.output


@pytest.mark.slow
def test_interrupted_run_is_surveyed_again(season, tmp_path):
    rows, single = season
    out = tmp_path / "batch"
    (out / "a").mkdir(parents=True)
    (out / "a" / "detections.csv").write_text("frame\n0\n")
    earlier = {"status": "interrupted", "input": {"path": str(rows / "a.db3")}}
    (out / "a" / "manifest.json").write_text(json.dumps(earlier))
    result = invoke("survey", rows / "a.db3", rows / "b.db3", "--out", out, "--jobs", "1", "--no-rerun")
    assert result.exit_code == 0, result.output
    assert "a: its earlier run is not finished (interrupted)" in result.output
    assert_same_results(out, single)
    assert "2 runs: 2 complete" in result.output


@pytest.mark.slow
def test_ctrl_c_stops_the_batch_cleanly(season, tmp_path):
    """SIGINT to the parent (as a terminal's Ctrl-C): the running survey ends as interrupted, the batch
    manifest says which runs were interrupted, and the next invocation surveys them."""
    import subprocess

    rows, single = season
    out = tmp_path / "batch"
    fieldsize = Path(sys.executable).with_name("fieldsize")
    proc = subprocess.Popen([str(fieldsize), "survey", str(rows / "a.db3"), str(rows / "b.db3"), "--out", str(out),
                             "--jobs", "1", "--no-rerun"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    while not (out / "a" / "detections.csv").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 130, output
    runs = runs_by_name(out)
    assert batch_json(out)["status"] == "interrupted"
    assert runs["a"]["status"] in ("interrupted", "complete"), runs
    assert runs["b"]["status"] == "interrupted" and runs["b"]["error"].startswith("not started"), runs
    if runs["a"]["status"] == "interrupted":
        assert json.loads((out / "a" / "manifest.json").read_text())["status"].startswith("interrupted")
    again = invoke("survey", rows / "a.db3", rows / "b.db3", "--out", out, "--jobs", "1", "--no-rerun", "--quiet")
    assert again.exit_code == 0, again.output
    assert_same_results(out, single)


@pytest.mark.slow
def test_export_of_a_batch_folder_counts_each_run_once(season, tmp_path):
    rows, single = season
    out = tmp_path / "batch"
    invoke("survey", rows, "--out", out, "--jobs", "2", "--no-rerun", "--quiet")
    merged = invoke("export", out, out / "a", "--out", tmp_path / "merged.json")
    assert merged.exit_code == 0, merged.output
    assert "counted once" in merged.output and "cut: not exported" in merged.output
    direct = invoke("export", single / "a", single / "b", "--out", tmp_path / "direct.json")
    assert direct.exit_code == 0, direct.output
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("merged.json", "direct.json"))
    assert sorted(a["per_run"]) == ["a", "b"]
    assert a["total"] == b["total"] and a["per_run"] == b["per_run"]


# ---------------------------------------------------------------- Dask


@pytest.fixture
def local_cluster():
    distributed = pytest.importorskip("dask.distributed", reason="dask[distributed] not installed (fieldsize[cluster])")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster


@pytest.mark.slow
def test_cluster_batch_equals_single_surveys(season, tmp_path, local_cluster):
    rows, single = season
    out = tmp_path / "batch"
    result = invoke("survey", rows, "--out", out, "--cluster", local_cluster.scheduler_address, "--no-rerun", "--quiet")
    assert result.exit_code == 1, result.output
    runs = runs_by_name(out)
    assert [runs[n]["status"] for n in ("a", "b", "cut")] == ["complete", "complete", "failed"]
    assert batch_json(out)["runner"].startswith("dask tcp://")
    assert_same_results(out, single)
    again = invoke("survey", rows, "--out", out, "--cluster", local_cluster.scheduler_address, "--no-rerun", "--quiet")
    assert [runs_by_name(out)[n]["status"] for n in GOOD] == ["skipped", "skipped"], again.output


@pytest.mark.slow
def test_cluster_worker_lost_mid_run_is_rerun(season, tmp_path, local_cluster, monkeypatch):
    from dask.distributed import Client

    rows, single = season
    out = tmp_path / "batch"
    killed: dict = {}

    def kill_a_worker_mid_run() -> None:
        with Client(local_cluster.scheduler_address) as client:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                busy = {addr: keys for addr, keys in client.processing().items() if keys}
                started = [n for n in GOOD if (out / n / "manifest.json").is_file()]
                if busy and started:
                    manifest = json.loads((out / started[0] / "manifest.json").read_text())
                    if manifest["status"] == "running":
                        addr = next((a for a, keys in busy.items() if any(f"-{started[0]}-" in str(k) for k in keys)),
                                    None)
                        if addr is None:
                            continue
                        pid = client.run(os.getpid, workers=[addr])[addr]
                        os.kill(pid, signal.SIGKILL)
                        killed.update(run=started[0], start=manifest["start_time"])
                        return
                time.sleep(0.02)

    killer = threading.Thread(target=kill_a_worker_mid_run)
    killer.start()
    result = invoke("survey", rows / "a.db3", rows / "b.db3", "--out", out, "--cluster",
                    local_cluster.scheduler_address, "--no-rerun", "--quiet")
    killer.join()
    assert killed, "no worker was killed mid-run"
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / killed["run"] / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["start_time"] != killed["start"]  # surveyed again
    assert_same_results(out, single)


def test_bench_report_gives_the_ratio_to_one_job():
    from fieldsize.bench.batch import BatchBench, JobsResult

    bench = BatchBench("tomato-d435", [Path("r0.db3"), Path("r1.db3")], 60, False,
                       [JobsResult(1, 100.0, 120, 2, 1.5), JobsResult(2, 62.5, 120, 2, 1.7, True)])
    report = bench.markdown("fieldsize bench batch")
    assert "| 1 | 100.0 | 120 | 1.20 | 1.00 | 2/2 | - | 1.5 |" in report
    assert "| 2 | 62.5 | 120 | 1.92 | 1.60 | 2/2 | yes | 1.7 |" in report
