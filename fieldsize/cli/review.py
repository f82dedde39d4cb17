"""`fieldsize review`: open a survey run in the Rerun viewer, or summarise its recording against its CSVs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, fail, handle_errors

NO_DISPLAY = "no display ($DISPLAY / $WAYLAND_DISPLAY unset): use --web to serve the viewer on 127.0.0.1, or --summary"


@handle_errors
def review_command(
    run: Annotated[Path, typer.Argument(metavar="RUN", help="The survey's --out folder (or its recording.rrd).")],
    web: Annotated[bool, typer.Option("--web", help="Serve the web viewer on 127.0.0.1 and print its address.")] = False,
    port: Annotated[
        int | None, typer.Option("--port", min=1, max=65535, help="--web: the web viewer's port [a free one].")] = None,
    seconds: Annotated[
        float | None, typer.Option("--seconds", min=0.0, help="--web: stop after this many seconds [at Ctrl-C].")] = None,
    summary: Annotated[
        bool, typer.Option("--summary", help="Print what the recording holds beside the same numbers from the CSVs.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="--summary as JSON.")] = False,
) -> None:
    """Review a survey run: its recording in the Rerun viewer, laid out by RUN/review.rbl (written each time).

    --summary exits 2 when the recording and the CSVs disagree, and 1 when the run cannot be checked (a
    missing or corrupt detections.csv, fruits.csv or manifest.json, each named). A killed run is compared
    over the frames its recording holds whole, and said to be killed at its last frame."""
    from fieldsize.review import (
        application_id,
        format_summary,
        has_display,
        open_native,
        open_run,
        save_review_blueprint,
        serve_web,
        summarize,
    )
    from fieldsize.review.viewer import Stopped, stop_on_signals

    folder = open_run(run)
    if summary or as_json:
        result = summarize(folder)
        typer.echo(json.dumps(result.to_dict(), indent=2) if as_json else format_summary(result))
        if result.disagreements:
            raise typer.Exit(2)
        if not result.checkable:
            raise typer.Exit(1)
        return
    if not web and not has_display():
        raise fail(NO_DISPLAY)
    blueprint = save_review_blueprint(folder.blueprint, application_id(folder.recording))
    try:  # SIGTERM and SIGHUP stop the viewer as Ctrl-C does: it never outlives this process
        with stop_on_signals():
            if web:
                serve_web(folder.recording, blueprint, port=port, seconds=seconds, on_ready=_announce)
                return
            code = open_native(folder.recording, blueprint)
    except Stopped as stopped:
        console.print(f"stopped ({stopped})")
        return
    except KeyboardInterrupt:  # the viewer got the Ctrl-C too; nothing of the run's is at stake
        console.print("stopped")
        return
    if code != 0:
        raise typer.Exit(code)


def _announce(url: str) -> None:
    console.print(f"serving the Rerun web viewer at {url}", soft_wrap=True)
    console.print("Ctrl-C stops it")
