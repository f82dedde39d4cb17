"""Where profiles come from, and which file a profile name means.

Search order, earlier wins: the folders in `$FIELDSIZE_PROFILE_PATH`, `./profiles/` in the current
folder, then the packages that distributions register in the `fieldsize.profiles` entry-point group
(fieldsize's own first, then others by distribution name). Standard library only, so that the CLI can
name the default profile without importing the survey stack.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from fieldsize.errors import ConfigError

PROFILE_PATH_ENV = "FIELDSIZE_PROFILE_PATH"
DEFAULT_PROFILE = "tomato-d435"
ENTRY_POINT_GROUP = "fieldsize.profiles"
BUILTIN_DISTRIBUTION = "fieldsize"
CURRENT_FOLDER = "./profiles"


@dataclass(frozen=True)
class ProfileDir:
    """One place profiles are searched; `error` is set for a registered package that cannot be read."""

    origin: str  # "$FIELDSIZE_PROFILE_PATH", "./profiles" or "DISTRIBUTION VERSION"
    path: Path | None
    error: str | None = None


@dataclass(frozen=True)
class ProfileFile:
    name: str
    path: Path
    origin: str
    shadowed: bool = False  # a profile of the same name comes earlier in the search order


def _distribution(ep: EntryPoint) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "unknown", "unknown"
    return dist.metadata["Name"], dist.version


def _precedence(ep: EntryPoint) -> tuple[int, str, str]:
    name = _distribution(ep)[0]
    return (0 if name == BUILTIN_DISTRIBUTION else 1, name.lower(), ep.value)


def package_dirs() -> list[ProfileDir]:
    """The profile folders of the installed distributions, in precedence order."""
    out: list[ProfileDir] = []
    seen: set[tuple[str, str]] = set()
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=_precedence):
        name, version = _distribution(ep)
        if (name, ep.value) in seen:
            continue
        seen.add((name, ep.value))
        origin = f"{name} {version}"
        if ep.attr:
            out.append(ProfileDir(origin, None, f"entry point '{ep.name}' = '{ep.value}' must name a package"))
            continue
        try:
            folder = resources.files(ep.module)
        except Exception as exc:  # a broken third-party package must not hide the other profiles
            out.append(ProfileDir(origin, None, f"package '{ep.module}' cannot be read: {type(exc).__name__}: {exc}"))
            continue
        if not isinstance(folder, Path):  # e.g. a zipped package: profiles must be files on disk
            out.append(ProfileDir(origin, None, f"package '{ep.module}' is not a folder on disk"))
            continue
        out.append(ProfileDir(origin, folder))
    return out


def search_dirs() -> list[ProfileDir]:
    """Every place searched, earlier first; one folder reached twice is searched once."""
    env = [p for p in os.environ.get(PROFILE_PATH_ENV, "").split(os.pathsep) if p]
    dirs = [ProfileDir(f"${PROFILE_PATH_ENV}", Path(p)) for p in env]
    dirs.append(ProfileDir(CURRENT_FOLDER, Path.cwd() / "profiles"))
    packages = package_dirs()
    # In a checkout ./profiles links to the built-in package's folder: report those files as the package's.
    package_label = {d.path.resolve(): d.origin for d in packages if d.path is not None}
    out: list[ProfileDir] = []
    seen: set[Path] = set()
    for d in dirs + packages:
        if d.path is None:
            out.append(d)
            continue
        real = d.path.resolve()
        if real not in seen:
            seen.add(real)
            out.append(ProfileDir(package_label.get(real, d.origin), d.path, d.error))
    return out


def profile_files() -> list[ProfileFile]:
    """Every *.yaml in the search order, those of a name already found marked `shadowed`."""
    out: list[ProfileFile] = []
    names: set[str] = set()
    for d in search_dirs():
        if d.path is None or not d.path.is_dir():
            continue
        for path in sorted(d.path.glob("*.yaml")):
            out.append(ProfileFile(path.stem, path, d.origin, shadowed=path.stem in names))
            names.add(path.stem)
    return out


def available() -> dict[str, Path]:
    """Profile names and the file each one means (earlier folders win)."""
    return {f.name: f.path for f in profile_files() if not f.shadowed}


def resolve(name_or_path: str) -> Path:
    """The file of a profile name, or the path itself when it looks like one."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists() or os.sep in name_or_path:
        if not p.is_file():
            raise ConfigError(f"profile file not found: {p}")
        return p
    found = available()
    if name_or_path not in found:
        raise ConfigError(f"unknown profile '{name_or_path}'; available: {', '.join(sorted(found)) or 'none'}")
    return found[name_or_path]
