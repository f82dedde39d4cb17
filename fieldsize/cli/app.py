"""`fieldsize`: the Typer application. Each command group lives in its own module.

The command modules import only typer and light modules at the top and the rest in their command
bodies, so that `fieldsize --help` and `--version` start fast (tests/test_cli_startup.py).
"""

from __future__ import annotations

import typer

from fieldsize import __version__
from fieldsize.cli import bench, calibrate, export, plugins, profiles, record, review, survey, synth

app = typer.Typer(
    name="fieldsize",
    help="Measure fruit position and size with depth cameras: calibrate, survey, export, review.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.command("survey")(survey.survey_command)
app.command("synth")(synth.synth_command)
app.command("record")(record.record_command)
app.command("export")(export.export_command)
app.command("review")(review.review_command)
app.add_typer(plugins.app, name="plugins")
app.add_typer(profiles.app, name="profiles")
app.add_typer(bench.app, name="bench")
app.add_typer(calibrate.app, name="calibrate")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fieldsize {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    pass


def main() -> None:
    app()


if __name__ == "__main__":
    main()
