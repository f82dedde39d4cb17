"""`fieldsize plugins list|show`: what is installed, what is broken, what options a plugin takes."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors

app = typer.Typer(help="List installed plugins and show their options.", no_args_is_help=True)


@app.command("list")
@handle_errors
def list_plugins() -> None:
    """Every installed plugin (detectors, samplers, sizers, trackers, sources) with its package and version;
    a broken one is listed with its error, and names that clash are reported after the table."""
    from rich.table import Table

    from fieldsize import registry

    table = Table(show_header=True, header_style="bold")
    for column in ("kind", "name", "package", "version", "status"):
        table.add_column(column)
    for info in registry.discover():
        status = "ok" if info.ok else f"[red]broken: {info.error}[/]"
        table.add_row(info.kind[:-1], info.name, info.distribution, info.version, status)
    console.print(table)
    for clash in registry.clashes():
        console.print(f"[yellow]name clash:[/] {clash}")


@app.command("show")
@handle_errors
def show_plugin(
    name: Annotated[str, typer.Argument(metavar="NAME", help="Plugin name, e.g. kmeans-planar.")],
    kind: Annotated[str | None, typer.Option(
        "--kind", help="detectors, samplers, sizers, trackers or sources (when names clash).",
    )] = None,
) -> None:
    """A plugin's description and options (from its Config model)."""
    from rich.table import Table

    from fieldsize import registry
    from fieldsize.errors import PluginError
    from fieldsize.protocols import KINDS

    kinds = [kind] if kind else [k for k in KINDS if name in registry.names(k)]
    if not kinds:
        everything = ", ".join(f"{k}: {', '.join(registry.names(k))}" for k in KINDS)
        raise PluginError(f"unknown plugin '{name}'; installed {everything}")
    info = registry.load_class(kinds[0], name)
    assert info.cls is not None
    console.print(f"[bold]{info.name}[/] ({info.kind[:-1]}, {info.distribution} {info.version}, {info.target})")
    doc = (info.cls.__doc__ or "").strip()
    if doc:
        console.print(doc)
    schema = info.cls.Config.model_json_schema()
    table = Table(show_header=True, header_style="bold")
    for column in ("option", "type", "default", "description"):
        table.add_column(column)
    for option, spec in schema.get("properties", {}).items():
        kind_name = spec.get("type") or " | ".join(s.get("type", "?") for s in spec.get("anyOf", []))
        table.add_row(option, str(kind_name), json.dumps(spec.get("default")), spec.get("description", ""))
    console.print(table)
