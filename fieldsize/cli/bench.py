"""`fieldsize bench speed|accuracy|counting|export|detection|batch|recording|memory|signals|onnx`: the benchmarks whose reports
docs/benchmarks/ keeps."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, err_console, handle_errors
from fieldsize.profile_files import DEFAULT_PROFILE

app = typer.Typer(
    help="Benchmarks: survey speed, location and size accuracy, fruit counting, export size classes, detection and "
    "batch throughput, recording size, memory over a long run, signals at random moments. "
    "Each prints a Markdown report; --write also saves it (docs/benchmarks/ keeps them).",
    no_args_is_help=True,
)


def _emit(report: str, write: Path | None) -> None:
    """Print a benchmark's Markdown report and, with --write, save it (docs/benchmarks/ keeps them)."""
    typer.echo(report)
    if write is not None:
        write.parent.mkdir(parents=True, exist_ok=True)
        write.write_text(report, encoding="utf-8")
        console.print(f"wrote {write}")


def _command_line() -> str:
    return "fieldsize " + " ".join(shlex.quote(a) for a in sys.argv[1:])


@app.command("speed")
@handle_errors
def speed(
    input: Annotated[str | None, typer.Argument(
        metavar="INPUT", help="Recording to survey (default: a cached synthetic 300-frame row).",
    )] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    frames: Annotated[int, typer.Option("--frames", "-n", min=1)] = 300,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Survey with logging on; print frames/s and ms per stage (decode, align, detect, sample, size, log)."""
    from fieldsize.bench.speed import run_speed

    result = run_speed(input, profile, frames)
    report = result.markdown(_command_line())
    _emit(report, write)


@app.command("accuracy")
@handle_errors
def accuracy(
    scenario: Annotated[
        list[str] | None, typer.Option("--scenario", "-s", help="Synthetic scenario(s) (default: lab, field, row).")
    ] = None,
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="Scene seeds, one recording each.")] = None,
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Frames per recording.")] = None,
    method: Annotated[
        list[str] | None,
        typer.Option("--method", "-m", help="SAMPLER+SIZER, repeatable (default: every sampler x sizer)."),
    ] = None,
    profile: Annotated[str, typer.Option("--profile", "-p", help="Profile whose detector all methods share.")] = DEFAULT_PROFILE,
    random: Annotated[int, typer.Option(
        "--random", min=0, help="Also score N randomised scenes (synth `random`, seeds 0..N-1 from --random-start) and report each "
        "figure's mean, sd and range over them; the fixed scenes then run only if --scenario names them.")] = 0,
    random_frames: Annotated[int, typer.Option("--random-frames", min=1, help="Frames per randomised scene.")] = 3,
    random_start: Annotated[int, typer.Option(
        "--random-start", min=0, help="First seed of the randomised scenes (scenes never tuned on: e.g. 100).")] = 0,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """RMSE and bias of X, Y, Z, height and width per method, location rate and ms per fruit."""
    from fieldsize.bench.accuracy import DEFAULT_SCENARIOS, markdown, run_accuracy
    from fieldsize.errors import ConfigError
    from fieldsize.synth import SCENARIOS

    names = scenario or ([] if random else list(DEFAULT_SCENARIOS))
    unknown = [s for s in names if s not in SCENARIOS]
    if unknown:
        raise ConfigError(f"unknown scenario {', '.join(unknown)}; scenarios: {', '.join(SCENARIOS)}")
    plan = {}
    for name in names:
        default_frames, default_seeds = DEFAULT_SCENARIOS.get(name, (None, (0,)))
        plan[name] = (frames or default_frames, tuple(seeds) if seeds else default_seeds)
    pairs = None
    if method:
        pairs = []
        for m in method:
            if "+" not in m:
                raise ConfigError(f"--method '{m}': expected SAMPLER+SIZER, e.g. kmeans-planar+depth-contour")
            sampler_name, sizer_name = m.split("+", 1)
            pairs.append((sampler_name, sizer_name))
    def progress(what: str) -> None:
        err_console.print(f"scoring {what} ...")

    results, skipped = run_accuracy(plan, pairs, profile, progress=progress) if plan else ([], {})
    if not random:
        _emit(markdown(results, skipped, _command_line(), profile), write)
        return
    from fieldsize.bench.random_scenes import accuracy_markdown, run_random_accuracy

    randomised = run_random_accuracy(random, random_frames, pairs, profile, progress=progress, first_seed=random_start)
    report = accuracy_markdown(randomised, results, _command_line(), profile)
    if results:
        report += "\n" + markdown(results, skipped, _command_line(), profile).replace(
            "# Accuracy of the location and sizing methods", "# The fixed scenes of the same command", 1)
    _emit(report, write)


@app.command("counting")
@handle_errors
def counting(
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="Row seeds (default 0-5).")] = None,
    frames: Annotated[int, typer.Option("--frames", "-n", min=10, help="Frames per row recording.")] = 300,
    profile: Annotated[str, typer.Option("--profile", "-p", help="Profile with a tracker.")] = DEFAULT_PROFILE,
    random: Annotated[int, typer.Option(
        "--random", min=0, help="Also count N randomised scenes (synth `random`, seeds 0..N-1 from --random-start) and report each "
        "figure's mean, sd and range over them; the row seeds then run only if --seed names them.")] = 0,
    random_frames: Annotated[int, typer.Option("--random-frames", min=3, help="Frames per randomised scene.")] = 10,
    random_start: Annotated[int, typer.Option(
        "--random-start", min=0, help="First seed of the randomised scenes (scenes never tuned on: e.g. 100).")] = 0,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Fruit counted in fruits.csv against the synthetic row's truth (found, duplicates, unmatched)."""
    from fieldsize.bench.counting import count_row, markdown

    results = []
    for seed in seeds or ([] if random else list(range(6))):
        err_console.print(f"counting row seed {seed} ...")
        results.append(count_row(seed, frames, profile))
    if not random:
        _emit(markdown(results, frames, profile, _command_line()), write)
        return
    from fieldsize.bench.random_scenes import counting_markdown, run_random_counting

    scenes = run_random_counting(random, random_frames, profile,
                                 progress=lambda what: err_console.print(f"counting {what} ..."), first_seed=random_start)
    report = counting_markdown(scenes, results, random_frames, profile, _command_line())
    if results:
        report += "\n" + markdown(results, frames, profile, _command_line()).replace(
            "# Counting fruit on a row", "# The fixed rows of the same command", 1)
    _emit(report, write)


@app.command("export")
@handle_errors
def export(
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="Row seeds, one run each (default 1, 2).")] = None,
    frames: Annotated[int, typer.Option("--frames", "-n", min=10, help="Frames per row recording.")] = 300,
    profile: Annotated[str, typer.Option("--profile", "-p", help="Profile with a tracker.")] = DEFAULT_PROFILE,
    out: Annotated[Path, typer.Option("--out", help="The export (FILE.csv; .json and .png beside it).")] = Path(
        "fieldsize-bench-export/export.csv"),
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """The size classes `fieldsize export` gives for synthetic rows against the true sizes of the same fruit."""
    import tempfile

    from fieldsize.bench.export_check import check_export, markdown

    chosen = seeds or [1, 2]
    with tempfile.TemporaryDirectory(prefix="fieldsize-export-") as tmp:
        check = check_export(chosen, frames, profile, Path(tmp), out)
    _emit(markdown(check, chosen, frames, profile, _command_line()), write)


@app.command("detection")
@handle_errors
def detection(
    images: Annotated[Path, typer.Argument(
        metavar="IMAGES", help="A folder of photos (jpg, png, ...).", exists=True, file_okay=False,
    )],
    labels: Annotated[Path | None, typer.Option("--labels", help="Their labels: YOLO, COCO, VOC or CSV (default: the photos' folder).")] = None,
    profile: Annotated[list[str] | None, typer.Option("--profile", "-p", help="Profile whose detector is scored; repeatable.")] = None,
    classes: Annotated[list[str] | None, typer.Option("--class", help="Score only labels of this class; repeatable.")] = None,
    iou: Annotated[float, typer.Option("--iou", min=0.05, max=0.95, help="Least IoU of a match.")] = 0.5,
    mosaic: Annotated[str | None, typer.Option("--mosaic", metavar="WxH", help="Score one WxH frame holding the small photos side by side at native size (small fruit in a large frame).")] = None,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Precision, recall and F1 of profiles' detectors on labelled photos (colour only, no depth check)."""
    from fieldsize.bench.detection import markdown, score_profiles
    from fieldsize.errors import ConfigError

    size = None
    if mosaic is not None:
        try:
            w, h = (int(v) for v in mosaic.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--mosaic '{mosaic}': expected WIDTHxHEIGHT, e.g. 1920x1080") from None
        if not (64 <= w <= 20000 and 64 <= h <= 20000):
            raise ConfigError(f"--mosaic '{mosaic}': width and height must be 64-20000 pixels")
        size = (w, h)
    scores = score_profiles(images, labels or images, profile or [DEFAULT_PROFILE], classes or [], iou, size)
    _emit(markdown(scores, images, iou, _command_line()), write)


@app.command("batch")
@handle_errors
def batch(
    recordings: Annotated[int, typer.Option("--recordings", "-r", min=1, help="Synthetic row recordings in the batch.")] = 4,
    frames: Annotated[int, typer.Option("--frames", "-n", min=1, help="Frames per recording.")] = 60,
    jobs: Annotated[list[int] | None, typer.Option("--jobs", "-j", min=1, help="Job counts to compare (repeatable; "
                                                   "default 1 and 2; 1 is always run).")] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    rerun: Annotated[bool, typer.Option("--rerun", help="Write recording.rrd too (default: off, as disk speed "
                                        "would dominate).")] = False,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Throughput of a `fieldsize survey` batch against the number of jobs on this machine (ratio to one job)."""
    from fieldsize.bench.batch import run_batch_bench

    result = run_batch_bench(profile, recordings, frames, tuple(jobs or (1, 2)), rerun,
                             progress=lambda what: err_console.print(f"surveying {what} ..."))
    _emit(result.markdown(_command_line()), write)


# --- recording size and memory (issues 12 and 13) ---------------------------------------------------------


@app.command("recording")
@handle_errors
def recording(
    input: Annotated[str | None, typer.Argument(
        metavar="INPUT", help="Recording to survey (default: the cached synthetic 300-frame row of `bench speed`).",
    )] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    frames: Annotated[int, typer.Option("--frames", "-n", min=1)] = 300,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """recording.rrd size per minute and the sink's ms per frame for each recording option (depth PNG/raw, rates)."""
    from fieldsize.bench.recording import markdown, run_recording

    input_spec, measured, quality, codecs, codec_note = run_recording(input, profile, frames)
    _emit(markdown(input_spec, profile, measured, quality, _command_line(), codecs, codec_note), write)


@app.command("memory")
@handle_errors
def memory(
    input: Annotated[str | None, typer.Argument(
        metavar="INPUT", help="Also survey this recording (Rerun on, then off), sampling memory every 100 frames.",
    )] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    frames: Annotated[int, typer.Option("--frames", "-n", min=400, help="Frames written (and surveyed).")] = 3000,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Memory (RSS) growth over a long recording: the Rerun sink alone (before/after), and a survey of INPUT."""
    from fieldsize.bench.memory import markdown, run_memory

    runs = run_memory(input, profile, frames, progress=lambda what: err_console.print(f"measuring {what} ..."))
    _emit(markdown(runs, input, profile, frames, _command_line()), write)


@app.command("onnx")
@handle_errors
def onnx(
    models: Annotated[list[Path], typer.Argument(
        metavar="MODEL", help="ONNX detector files (YOLOX, Ultralytics YOLO or YOLO-seg exports), or folders of them.",
    )],
    photos: Annotated[Path | None, typer.Option(
        "--photos", help="A folder of photos to fill the frames with (default: a fixed random texture).",
    )] = None,
    repeats: Annotated[int, typer.Option("--repeats", "-r", min=1, help="Timed calls per case (the median).")] = 5,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """ONNX detectors on the CPU at their own input sizes, on 640x480 and 1920x1080 frames, whole and in tiles."""
    from fieldsize.bench.onnx_speed import markdown, model_files, run_onnx_speed
    from fieldsize.sources.folder import COLOR_SUFFIXES

    files = model_files(models)
    chosen = sorted(p for p in photos.iterdir() if p.suffix.lower() in COLOR_SUFFIXES)[:6] if photos else []
    timings, notes = run_onnx_speed(files, chosen, repeats)
    _emit(markdown(timings, notes, chosen, repeats, _command_line()), write)


@app.command("signals")
@handle_errors
def signals(
    input: Annotated[str | None, typer.Argument(
        metavar="INPUT", help="Recording to survey (default: a cached synthetic 600-frame row).",
    )] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    trials: Annotated[int, typer.Option("--trials", "-t", min=1, help="Signalled surveys (SIGINT, SIGTERM, SIGHUP in turn).")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the signals' order and moments.")] = 0,
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Frames per survey (default: all).")] = None,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """SIGINT, SIGTERM and SIGHUP at seeded random moments of a survey (child processes): per trial the exit code,
    frames committed and whether `review --summary` accepts what it left."""
    from fieldsize.bench.signals import markdown, run_signals

    if input is None:
        from fieldsize.bench.speed import bench_recording

        input = str(bench_recording(600))
    ref, results = run_signals(input, profile, trials, seed, frames,
                               progress=lambda what: err_console.print(what, markup=False, emoji=False))
    _emit(markdown(ref, results, input, profile, seed, _command_line()), write)
