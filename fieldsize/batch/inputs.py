"""What `fieldsize survey` was given -> the inputs of a batch, one run each.

An argument is a recording or folder of frames (an input itself), a folder of recordings (a folder that is
not an input itself: the inputs directly inside it), a glob (`rows/*.db3`), or a text file listing inputs
(`@list.txt`, or any `.txt` file): one per line, `#` starts a comment, relative paths start at the list
file's folder; a line may be a folder of recordings or a glob as well."""

from __future__ import annotations

import glob
from pathlib import Path

from fieldsize.errors import ConfigError, SourceError

GLOB_CHARS = frozenset("*?[")
LIST_SUFFIX = ".txt"


def is_glob(spec: str) -> bool:
    return bool(GLOB_CHARS & set(spec)) and not Path(spec).expanduser().exists()


def is_list_file(spec: str) -> bool:
    return spec.startswith("@") or (spec.lower().endswith(LIST_SUFFIX) and Path(spec).expanduser().is_file())


def _accepted(spec: str) -> bool:
    from fieldsize.sources.resolve import find_source

    return find_source(spec) is not None


def recordings_in(folder: Path) -> list[str]:
    """The inputs directly inside `folder` (recordings, folders of frames), in name order."""
    children = sorted(child for child in folder.iterdir() if not child.name.startswith("."))
    return [str(child) for child in children if _accepted(str(child))]


def is_recordings_folder(spec: str) -> bool:
    """A folder that is not an input itself (no source accepts it) but holds inputs."""
    path = Path(spec).expanduser()
    return path.is_dir() and not _accepted(spec) and bool(recordings_in(path))


def is_batch(specs: list[str]) -> bool:
    """Whether the arguments make a batch; a single plain input keeps the one-run survey."""
    if len(specs) != 1:
        return len(specs) > 1
    spec = specs[0]
    return is_glob(spec) or is_list_file(spec) or is_recordings_folder(spec)


def _list_lines(spec: str) -> list[str]:
    path = Path(spec[1:] if spec.startswith("@") else spec).expanduser()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SourceError(f"cannot read the list of inputs {path}: {exc.strerror or exc}") from None
    entries = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            entry = Path(line).expanduser()
            entries.append(str(entry if entry.is_absolute() else path.parent / entry))
    if not entries:
        raise SourceError(f"the list of inputs {path} names no input")
    return entries


def _expand_one(spec: str, from_list: bool) -> list[str]:
    if is_list_file(spec):
        if from_list:
            raise ConfigError(f"{spec}: a list of inputs may not name another list")
        return [found for line in _list_lines(spec) for found in _expand_one(line, True)]
    if is_glob(spec):
        matches = sorted(glob.glob(str(Path(spec).expanduser())))
        if not matches:
            raise SourceError(f"no input matches {spec}")
        return [m for m in matches if not Path(m).is_dir() or _accepted(m)] or matches
    if is_recordings_folder(spec):
        return recordings_in(Path(spec).expanduser())
    return [spec]


def expand_inputs(specs: list[str]) -> list[str]:
    """Every input the arguments name, in order, each once (the same file reached twice is one run)."""
    found: list[str] = []
    seen: set[Path] = set()
    for spec in specs:
        for entry in _expand_one(spec, False):
            key = Path(entry).expanduser().resolve()
            if key not in seen:
                seen.add(key)
                found.append(entry)
    if not found:
        raise SourceError("no inputs given")
    return found
