"""The opening lines every benchmark report shares: its title, the command that made it, the machine."""

from __future__ import annotations

import os
import platform
import time


def report_header(title: str, command: str) -> list[str]:
    """Markdown lines: `# title`, the command, and the machine, Python version and date, each a paragraph."""
    return [
        f"# {title}",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, Python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d')}",
        "",
    ]
