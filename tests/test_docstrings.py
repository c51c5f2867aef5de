"""Every public function and method of slipcli documents its parameters (python-control's
docstrings_test habit), and every physical quantity its unit.

A parameter is documented when its docstring names it as a word. A float or array
parameter whose name carries no unit suffix (`time_s`, `force_n`, ...: the house style)
must give its unit in brackets on a docstring line that names it, "[m/s]", with "[-]" for
a dimensionless number and "[bool]" for a mask; a dict of arrays carries the units in
its keys (`x_m`, `v_mps`). Click commands document their options
through `help=` and their arguments in the command's docstring.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from collections.abc import Callable, Iterator

import click
import pytest

import slipcli

# A name ending in one of these carries its unit (STYLE.md: units in names).
UNIT_SUFFIX = re.compile(
    r"_(s|ms|ns|hz|m|mm|mps|mps2|n|nm|kg|kgm2|rad|deg|rad_s|rad_s2|v|a|w|pct"
    r"|ns_per_m|ns_per_rad|nms_per_rad|m_per_n|m_per_rad)$"
)
PHYSICAL = re.compile(r"\bfloat\b|ndarray")
SKIP_PARAMS = {"self", "cls"}


def _modules() -> list:
    names = [m.name for m in pkgutil.walk_packages(slipcli.__path__, "slipcli.")]
    return [slipcli] + [importlib.import_module(n) for n in names if not n.endswith("__main__")]


def public_functions() -> Iterator[tuple[str, Callable]]:
    """(module:qualname, function) of every public function and method slipcli defines."""
    for module in _modules():
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj):
                yield f"{module.__name__}:{name}", obj
            elif inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    func = getattr(member, "__func__", member)  # classmethod, staticmethod
                    if not attr.startswith("_") and inspect.isfunction(func):
                        yield f"{module.__name__}:{name}.{attr}", func


def problems(func: Callable) -> list[str]:
    """What `func`'s docstring fails to say about its parameters (empty: all said)."""
    doc = inspect.getdoc(func)
    if not doc:
        return ["no docstring"]
    lines = doc.splitlines()
    out = []
    for param in inspect.signature(func).parameters.values():
        if param.name in SKIP_PARAMS:
            continue
        word = re.compile(rf"(?<![\w.]){re.escape(param.name)}\b")
        mentions = [line for line in lines if word.search(line)]
        if not mentions:
            out.append(f"{param.name}: not documented")
            continue
        annotation = param.annotation
        if not isinstance(annotation, str):
            annotation = getattr(annotation, "__name__", str(annotation))
        physical = (
            PHYSICAL.search(annotation)
            and not annotation.startswith("dict")
            and not UNIT_SUFFIX.search(param.name)
        )
        if physical and not any(re.search(r"\[[^\]\s][^\]]*\]", line) for line in mentions):
            out.append(f"{param.name}: no [unit] on a line naming it")
    return out


def test_every_public_function_documents_its_parameters_with_units():
    found = {name: problems(func) for name, func in public_functions()}
    bad = [f"{name}: {'; '.join(p)}" for name, p in found.items() if p]
    assert len(found) > 150  # the walk found the package's functions
    assert not bad, f"{len(bad)} of {len(found)} public functions:\n" + "\n".join(bad)


def _commands() -> Iterator[tuple[str, click.Command]]:
    group = importlib.import_module("slipcli.cli").cli

    def walk(prefix: str, command: click.Command) -> Iterator[tuple[str, click.Command]]:
        yield prefix, command
        for name, sub in getattr(command, "commands", {}).items():
            yield from walk(f"{prefix} {name}", sub)

    yield from walk("slipcli", group)


def test_every_command_documents_its_options_and_arguments():
    bad = []
    for name, command in _commands():
        text = command.help or ""
        if not text.strip():
            bad.append(f"{name}: no docstring")
        for param in command.params:
            if isinstance(param, click.Option) and not (param.help or "").strip():
                bad.append(f"{name} {param.opts[0]}: no help")
            elif isinstance(param, click.Argument) and param.human_readable_name not in text:
                bad.append(f"{name} {param.human_readable_name}: not in the docstring")
    assert not bad, "\n".join(bad)


# The checker can fail: each of these is reported.


def _no_doc(x_m: float) -> float:
    return x_m


def _missing(time_s: float, gain: float) -> float:
    """Scale `time_s`."""
    return time_s * gain


def _no_unit(v: float) -> float:
    """Return v, the body speed."""
    return v


def _fine(v: float, mask: list, flag: bool = False) -> float:
    """Return v, the body speed [m/s]; mask where it counts [bool]; flag: do nothing."""
    return v


@pytest.mark.parametrize(
    ("func", "expected"),
    [
        (_no_doc, ["no docstring"]),
        (_missing, ["gain: not documented"]),
        (_no_unit, ["v: no [unit] on a line naming it"]),
        (_fine, []),
    ],
)
def test_the_checker_reports_what_is_missing(func, expected):
    assert problems(func) == expected
