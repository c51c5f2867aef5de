"""Reading a robot file's YAML safely: bounded size, no aliases, and every key's line.

Only the YAML level lives here (text -> data and line numbers); slipcli/robot.py checks
the data against its schema.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from slipcli.errors import ConfigError, printable

MAX_FILE_BYTES = 1_000_000  # a robot file is a few KB; refuse anything near this
MAX_DEPTH = 20  # sections hold keys: two levels; deep nesting only exhausts the stack

KeyPath = tuple[str, ...]


class Refused(yaml.composer.ComposerError):
    """YAML that is valid but refused in a robot file (aliases, deep nesting)."""


class RobotLoader(yaml.SafeLoader):
    """PyYAML's safe loader with no anchors or aliases, and `1e-3` read as a number.

    Aliases let a few hundred bytes expand to gigabytes, and a robot file has no use for
    them; nesting is limited to MAX_DEPTH (PyYAML composes recursively). YAML 1.1 (PyYAML)
    reads `1e-3` as text; YAML 1.2 and people read it as 0.001.
    """

    depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        """yaml's compose_node (`parent`, `index` as there), refusing anchors, aliases and
        nesting deeper than MAX_DEPTH.
        """
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            problem = "anchors and aliases (& and *) are not allowed in a robot file"
            raise Refused(None, None, problem, event.start_mark)
        if self.depth >= MAX_DEPTH:
            problem = f"nested deeper than {MAX_DEPTH} levels (a robot file needs 3)"
            raise Refused(None, None, problem, event.start_mark)
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


RobotLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


Lines = dict[KeyPath, int]
Repeats = list[tuple[KeyPath, int]]


def load_text(text: str) -> tuple[Any, Lines, Repeats]:
    """Parse `text` once: the document, each key path's 1-based line, and repeated keys."""
    loader = RobotLoader(text)
    try:
        root = loader.get_single_node()
        data = loader.construct_document(root) if root is not None else None
    finally:
        loader.dispose()
    lines: Lines = {}
    repeats: Repeats = []

    def walk(node: yaml.Node, path: KeyPath) -> None:
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                sub = (*path, str(key_node.value))
                if sub in lines:
                    repeats.append((sub, key_node.start_mark.line + 1))
                else:
                    lines[sub] = key_node.start_mark.line + 1
                walk(value_node, sub)

    if root is not None:
        walk(root, ())
    return data, lines, repeats


def key_lines(text: str) -> tuple[Lines, Repeats]:
    """Each key path's 1-based line in `text`, and the repeats of a key within one mapping."""
    return load_text(text)[1:]


def by_line(problems: list[str], source: str) -> list[str]:
    """`problems` in file order (`source:LINE: ...`); those without a line first."""

    def line(problem: str) -> int:
        number = problem[len(source) + 1 :].split(":", 1)[0]
        return int(number) if number.isdigit() else 0

    return sorted(problems, key=line)


def read_robot_yaml(path: Path) -> tuple[Any, dict[KeyPath, int], list[str]]:
    """The robot file at `path`: its data, its key lines, and one problem per key given twice.

    Every failure to read or parse is a ConfigError naming the file (and line).
    """
    name = printable(str(path))
    try:
        with path.open("rb") as stream:  # bounded: also a device or a pipe
            raw = stream.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ConfigError(f"{name}: too big for a robot file (over {MAX_FILE_BYTES} bytes)")
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{name}: robot file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{name}: is a directory, expected a robot YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc  # OSError's text repeats the path
        raise ConfigError(f"{name}: cannot read robot file: {reason}") from None
    try:
        data, lines, repeats = load_text(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        kind = "" if isinstance(exc, Refused) else "YAML syntax error: "
        raise ConfigError(f"{name}{line}: {kind}{problem}") from None
    except ValueError as exc:  # Python refuses integers of more than 4300 digits
        problem = "a number has too many digits" if "digits" in str(exc) else str(exc)
        raise ConfigError(f"{name}: a value cannot be read: {problem}") from None
    twice = [
        f"{name}:{line}: {printable('.'.join(key))}: given twice (first on line {lines[key]})"
        for key, line in repeats
    ]
    return data, lines, twice


def set_section_values(text: str, section: str, values: dict[str, tuple[str, str]]) -> str:
    """`text` with `section:` keys set to rendered values, everything else untouched.

    `values` maps key -> (YAML scalar, comment for a newly added key). An existing key
    keeps its line, indentation and comment; a missing key is added at the top of the
    section (the section is appended if missing).
    """
    lines = text.splitlines()
    where = key_lines(text)[0] if text.strip() else {}
    for key, (rendered, comment) in values.items():
        added = f"{key}: {rendered}" + (f"  # {comment}" if comment else "")
        line = where.get((section, key))
        if line is not None:
            head, _, rest = lines[line - 1].partition(":")
            kept = rest[rest.index("#") :] if "#" in rest else ""
            lines[line - 1] = f"{head}: {rendered}" + (f"  {kept}" if kept else "")
            continue
        start = where.get((section,))
        if start is None:
            lines += [f"{section}:", f"  {added}"]
        else:
            children = [n for path, n in where.items() if path[:1] == (section,) and len(path) == 2]
            indent = "  "
            if children:
                first = lines[min(children) - 1]
                indent = first[: len(first) - len(first.lstrip())]
            lines.insert(start, f"{indent}{added}")
        where = key_lines("\n".join(lines) + "\n")[0]
    return "\n".join(lines) + "\n"
