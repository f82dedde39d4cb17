"""An earlier run that `survey --overwrite` replaces: set aside, not removed, until the new run has a frame.

Removing the earlier run's files before the new run has measured anything would lose it to a failure at
the first frame, a signal during start-up or a bad input found late. So its files (RUN_FILES and the
temporary files a killed run may have left) are moved into a hidden folder of their own inside the run
folder (`.fieldsize-earlier.<random>`, on the same file system: a rename each). Once the new run has
committed its first frame they are removed (`discard`); when the new run ends with no frame committed,
however it ends (an error, a signal, a second signal's exit at once), the new run's files are removed and
the earlier ones moved back as they were (`restore`).

A process killed with `kill -9` in between leaves the folder behind; the next survey into the run folder
names it (`leftovers`), and nothing in it is removed.
"""

from __future__ import annotations

import os
import secrets
import shutil
import threading
from pathlib import Path

from fieldsize.errors import SinkError
from fieldsize.sinks.output_files import temp_pattern

# What a survey (and `fieldsize review`, its review.rbl) writes into the run folder: the files that
# replacing a run sets aside, so that nothing of the earlier run is left beside the new one; with the
# temporary files a killed run may have left (RUN_TEMP_FILES: unique names, and those of older versions).
RUN_FILES = ("manifest.json", "detections.csv", "fruits.csv", "recording.rrd", "review.rbl", ".manifest.json.tmp")
RUN_TEMP_FILES = (temp_pattern("manifest.json"), temp_pattern("fruits.csv"), "fruits.csv.tmp")
RUN_MARKERS = ("manifest.json", "detections.csv")  # a folder holding one of these holds a run
ASIDE_PREFIX = ".fieldsize-earlier."


def run_files(out_dir: Path) -> list[Path]:
    """The run files present in `out_dir` (links included: they are moved, never followed)."""
    named = [out_dir / name for name in RUN_FILES]
    temps = sorted({path for pattern in RUN_TEMP_FILES for path in out_dir.glob(pattern)})
    return [path for path in named + temps if path.is_symlink() or path.exists()]


def leftovers(out_dir: Path) -> list[Path]:
    """Folders of earlier runs set aside by surveys that were killed before they could settle them."""
    return sorted(path for path in out_dir.glob(ASIDE_PREFIX + "*") if path.is_dir() and not path.is_symlink())


class EarlierRun:
    """The files of the run that was in the folder, held aside in `folder` until `discard` or `restore`."""

    def __init__(self, out_dir: Path, folder: Path, names: list[str]) -> None:
        self.out_dir = out_dir
        self.folder = folder
        self.names = names
        self.settled = False
        self._lock = threading.RLock()  # a second signal's exit may restore from the signal watcher thread

    @classmethod
    def set_aside(cls, out_dir: Path) -> EarlierRun | None:
        """Move the run files of `out_dir` into a new hidden folder in it; None when there are none."""
        present = run_files(out_dir)
        if not present:
            return None
        while True:
            folder = out_dir / f"{ASIDE_PREFIX}{secrets.token_hex(4)}"
            try:
                folder.mkdir(mode=0o700)
                break
            except FileExistsError:
                continue
            except OSError as exc:
                raise SinkError(f"cannot set the earlier run in {out_dir} aside: {exc.strerror or exc}") from None
        earlier = cls(out_dir, folder, [])
        try:
            for path in present:
                os.rename(path, folder / path.name)
                earlier.names.append(path.name)
        except OSError as exc:
            earlier.restore(remove_new=False)  # those moved so far go back beside the rest
            raise SinkError(f"cannot set the earlier run's {path.name} in {out_dir} aside: "
                            f"{exc.strerror or exc}") from None
        return earlier

    def discard(self) -> bool:
        """The new run has its first frame: remove the earlier run's files for good (True when done here)."""
        with self._lock:
            if self.settled:
                return False
            self.settled = True
        shutil.rmtree(self.folder, ignore_errors=True)
        return True

    def restore(self, remove_new: bool = True) -> bool:
        """Remove the new run's files and move the earlier run's back (True when it was done here). Never
        raises: what cannot be moved back stays in `folder`, which `leftovers` names to the next survey."""
        with self._lock:
            if self.settled:
                return False
            self.settled = True
            for path in run_files(self.out_dir) if remove_new else ():
                try:
                    path.unlink()
                except OSError:
                    pass
            kept = False
            for name in self.names:
                try:
                    os.replace(self.folder / name, self.out_dir / name)
                except OSError:
                    kept = True
            if not kept:
                try:
                    self.folder.rmdir()
                except OSError:
                    pass
            return True
