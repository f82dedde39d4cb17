"""The CLI's edge: the only place domain errors become one printed line and an exit code."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console

from fieldsize.errors import FieldsizeError

F = TypeVar("F", bound=Callable[..., Any])

err_console = Console(stderr=True, highlight=False, soft_wrap=True)
console = Console(highlight=False)


def fail(message: str, code: int = 1) -> typer.Exit:
    from rich.text import Text

    # The message is printed as it is: a path or an extra like fieldsize[cluster] is no markup.
    err_console.print(Text.assemble(("error:", "bold red"), " ", message), emoji=False)
    return typer.Exit(code)


def exit_on_next_signal() -> None:
    """The process is going down after a signal: another one ends it at once, even in a library's C code
    (the interpreter's shutdown can wait on one's threads)."""
    import signal

    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)


def handle_errors(func: F) -> F:
    """Print a FieldsizeError as `error: <message>` and exit 1; an interrupt exits 128 + the signal's number
    (Ctrl-C 130, SIGTERM 143, SIGHUP 129: fieldsize.signals) with a short note."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except FieldsizeError as exc:
            raise fail(str(exc).replace("\n", " ")) from None
        except KeyboardInterrupt as exc:
            by = ""
            if getattr(exc, "signum", None) is not None:  # fieldsize.signals.Interrupted: a signal from outside
                by = f" by {exc}"
                exit_on_next_signal()
            err_console.print(f"interrupted{by}: everything measured so far has been written",
                              emoji=False, markup=False)
            raise typer.Exit(getattr(exc, "exit_code", 130)) from None

    return wrapper  # type: ignore[return-value]
