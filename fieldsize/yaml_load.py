"""The one YAML loader for every file fieldsize reads (profiles, camera.yaml, calibration files, label
names): safe, and strict where PyYAML is lax or fails badly.

- A key given twice in one mapping is an error naming the key and both lines (PyYAML keeps the last).
- Nesting deeper than MAX_DEPTH is an error (PyYAML recurses until RecursionError).
- A file that is not UTF-8 text is an error naming the file (and the byte), not a UnicodeDecodeError.

Messages name the place and the problem, never the file's text: a file that is not a fieldsize file (a
profile path mistyped as /etc/shadow) must not be echoed. The loaders raise `YamlProblem`, which callers
turn into their own FieldsizeError (ConfigError, SourceError) with the file's path in front.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from fieldsize.errors import FieldsizeError

MAX_DEPTH = 100  # no fieldsize file nests deeper than about 6
_PROBLEM_CHARS = 80
_SHOWN_KEY = re.compile(r"^[\w.\-]{1,40}$")  # a key that looks like a setting's name is shown; others are not


class YamlProblem(ValueError):
    """Text that is not acceptable YAML; the message is one line without the path. `line` (1-based) is
    where the problem is, when known."""

    def __init__(self, message: str, line: int | None = None) -> None:
        super().__init__(message)
        self.line = line


def _line(mark: Any) -> int | None:
    return mark.line + 1 if mark is not None else None


def _where(mark: Any) -> str:
    return f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""


def _shown_key(key: Any) -> str:
    text = str(key)
    return f"'{text}'" if isinstance(key, (str, int, float, bool)) and _SHOWN_KEY.match(text) else "a key"


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader refusing duplicate keys and deep nesting."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YamlProblem(f"nested more than {MAX_DEPTH} levels deep{_where(mark)}", _line(mark))
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # `<<: *base` may be overridden by the keys beside it
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first_line.get(key)
                except TypeError:
                    continue  # an unhashable key: the base class reports it
                line = key_node.start_mark.line + 1
                if seen is not None:
                    raise YamlProblem(f"duplicate key {_shown_key(key)} at line {line} (first at line {seen})", line)
                first_line[key] = line
        return super().construct_mapping(node, deep)


def loads(text: str) -> Any:
    """The YAML document in `text`; YamlProblem (one line, no text from the document) when it is not one."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        problem = " ".join(str(exc.problem or exc.context or "invalid syntax").split())[:_PROBLEM_CHARS]
        mark = exc.problem_mark
        raise YamlProblem(f"malformed YAML{_where(mark)}: {problem}", _line(mark)) from None
    except yaml.reader.ReaderError as exc:
        raise YamlProblem(f"not YAML text: a control character at position {exc.position}") from None
    except yaml.YAMLError:
        raise YamlProblem("malformed YAML") from None
    except RecursionError:  # the composer's limit stops this first; kept for constructs it does not see
        raise YamlProblem(f"nested more than {MAX_DEPTH} levels deep") from None


def read_text(path: str | Path, error: type[FieldsizeError], what: str) -> str:
    """A UTF-8 text file's text; `error` naming `what` and the path when it cannot be read or is not text."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} {path} is a folder, not a file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or type(exc).__name__}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text (byte {exc.start})") from None


def load_file(path: str | Path, error: type[FieldsizeError], what: str) -> Any:
    """The YAML document in the file at `path`; `error` with the path in front on any problem."""
    text = read_text(path, error, what)
    try:
        return loads(text)
    except YamlProblem as exc:
        raise error(f"{path}: {exc}") from None
