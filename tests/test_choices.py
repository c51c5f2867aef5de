"""Choices are types (issue 18 point 4): one Literal per choice in slipcli/choices.py, whose
values the robot file's schema accepts, click offers and the code compares against.

A comparison of a choice field (`robot.log.encoder_side == "wheel"`) or of a parameter
annotated with a choice type against a string that is not one of its values is a typo
that no run would report: the source is scanned for them here.
"""

from __future__ import annotations

import ast
import dataclasses
import typing
from pathlib import Path

import pytest

import slipcli.choices as choices
import slipcli.robot as robot_module
from slipcli.choices import TABLE_SUFFIXES, is_parquet, table_suffix

PACKAGE = Path(__file__).resolve().parents[1] / "slipcli"

CHOICE_TYPES: dict[str, tuple[str, ...]] = {
    name: typing.get_args(obj)
    for name, obj in vars(choices).items()
    if typing.get_origin(obj) is typing.Literal
}


def _field_choices() -> dict[str, tuple[str, ...]]:
    """Robot-file field name -> its values, for every field typed with a Literal."""
    out: dict[str, tuple[str, ...]] = {}
    for obj in vars(robot_module).values():
        if not (dataclasses.is_dataclass(obj) and isinstance(obj, type)):
            continue
        for name, hint in typing.get_type_hints(obj).items():
            if typing.get_origin(hint) is typing.Literal:
                values = typing.get_args(hint)
                assert out.get(name, values) == values, f"{name}: two meanings"
                out[name] = values
    return out


FIELD_CHOICES = _field_choices()


def _strings(node: ast.expr) -> list[str] | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        items = [_strings(e) for e in node.elts]
        if all(i is not None for i in items):
            return [s for i in items for s in i]
    return None


def _annotated(func: ast.FunctionDef | ast.AsyncFunctionDef) -> dict[str, tuple[str, ...]]:
    """Parameters and local names of `func` annotated with a choice type (`model: TuneModel`,
    `mode: StartMode = est.start`)."""
    named = [(a.arg, a.annotation) for a in (*func.args.posonlyargs, *func.args.args,
                                            *func.args.kwonlyargs)]  # fmt: skip
    named += [
        (node.target.id, node.annotation)
        for node in ast.walk(func)
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
    ]
    out = {}
    for arg, annotation in named:
        text = ast.unparse(annotation).strip("'\"") if annotation is not None else ""
        values = CHOICE_TYPES.get(text.split(" | ")[0])
        if values is not None:
            out[arg] = values
    return out


def wrong_comparisons(source: str, filename: str) -> list[str]:
    """`file:line: 'value' is not one of ...` for each comparison against a non-member."""
    found = []

    def check(node: ast.Compare, names: dict[str, tuple[str, ...]]) -> None:
        if len(node.ops) != 1 or not isinstance(
            node.ops[0], (ast.Eq, ast.NotEq, ast.In, ast.NotIn)
        ):
            return
        left, right = node.left, node.comparators[0]
        for subject, other in ((left, right), (right, left)):
            allowed = None
            if isinstance(subject, ast.Attribute):
                allowed = FIELD_CHOICES.get(subject.attr)
            elif isinstance(subject, ast.Name):
                allowed = names.get(subject.id)
            values = _strings(other)
            if allowed is None or values is None:
                continue
            for value in values:
                if value not in allowed:
                    found.append(
                        f"{filename}:{node.lineno}: {ast.unparse(subject)} compared with"
                        f" {value!r}, not one of {allowed}"
                    )

    def visit(node: ast.AST, names: dict[str, tuple[str, ...]]) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names = {**names, **_annotated(node)}
        if isinstance(node, ast.Compare):
            check(node, names)
        for child in ast.iter_child_nodes(node):
            visit(child, names)

    visit(ast.parse(source), {})
    return found


def test_every_robot_file_choice_comes_from_slipcli_choices():
    """The schema's choices of each key are exactly its field's Literal values, and those
    Literals are the ones in slipcli/choices.py (one source)."""
    bad = []
    for section, (attr, keys) in robot_module._SCHEMA.items():
        hints = typing.get_type_hints(type(getattr(robot_module.Robot(), attr)))
        for key, spec in keys.items():
            hint = hints[key]
            if typing.get_origin(hint) is not typing.Literal:
                assert not spec.choices, f"{section}.{key}: choices without a Literal type"
                continue
            values = typing.get_args(hint)
            if tuple(spec.choices) != values:
                bad.append(f"{section}.{key}: schema {spec.choices} != type {values}")
            if values not in CHOICE_TYPES.values():
                bad.append(f"{section}.{key}: {values} is not a type of slipcli/choices.py")
    assert not bad, "\n".join(bad)
    assert {"start", "encoder_input", "encoder_side", "torque_side", "joint_side"} <= set(
        FIELD_CHOICES
    )


def test_no_comparison_with_a_value_outside_its_choice():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        bad += wrong_comparisons(path.read_text(encoding="utf-8"), str(path.relative_to(PACKAGE)))
    assert not bad, "\n".join(bad)


def test_the_scan_catches_a_typo():
    source = (
        "def f(robot, model: TuneModel):\n"
        "    if robot.log.encoder_side == 'wheels':\n"
        "        pass\n"
        "    if model in ('constant', 'linaer'):\n"
        "        pass\n"
        "    mode: StartMode = robot.estimator.start\n"
        "    return robot.estimator.start != 'rest' and mode == 'moveing'\n"
    )
    found = wrong_comparisons(source, "x.py")
    assert [f.split(":")[1] for f in found] == ["2", "4", "7"]
    assert "'wheels'" in found[0] and "'linaer'" in found[1] and "'moveing'" in found[2]


def test_tune_model_choices_are_the_commands():
    import click

    from slipcli.cli import cli

    command = cli.commands["tune-fdr"]
    model = next(p for p in command.params if p.name == "model")
    assert isinstance(model.type, click.Choice)
    assert tuple(model.type.choices) == choices.TUNE_MODELS
    reference = next(p for p in command.params if p.name == "reference")
    assert tuple(reference.type.choices) == choices.TUNE_REFERENCES == ("truth", "vo")


def test_tune_from_python_refuses_an_unknown_reference(tmp_path):
    """run_tune, the Python face of tune-fdr, checks --reference as click does (a value
    outside the choice would silently fit against VO)."""
    from slipcli.errors import ConfigError
    from slipcli.pipeline.tune import run_tune

    with pytest.raises(ConfigError, match=r"--reference must be one of truth, vo, got 'gt'"):
        run_tune([tmp_path / "run.csv"], reference="gt")


@pytest.mark.parametrize(
    ("name", "suffix", "parquet"),
    [
        ("run.csv", ".csv", False),
        ("RUN.CSV.GZ", ".csv.gz", False),
        ("a.b.parquet", ".parquet", True),
        ("x.pq", ".pq", True),
        ("run.gz", None, False),
        ("run.mcap", None, False),
        ("csv", None, False),
    ],
)
def test_table_suffix_is_the_longest_known_one(name, suffix, parquet):
    assert table_suffix(name) == suffix
    assert is_parquet(name) is parquet


def test_every_table_suffix_is_read_and_written(tmp_path):
    """Reading (logs.table) and writing (report.files) accept the same suffixes."""
    import numpy as np
    from conftest import simulated

    from slipcli.logs.table import read_table
    from slipcli.report.files import write_table
    from slipcli.robot import Robot

    cols = {k: v[:200] for k, v in simulated(scenario="paper", seed=1).items()}
    for suffix in TABLE_SUFFIXES:
        path = tmp_path / f"run{suffix}"
        write_table(cols, path)
        log = read_table(path, Robot())
        assert log.time_s.size == 200, suffix
        np.testing.assert_allclose(log.torque_l_nm, cols["torque_l"], rtol=0, atol=1e-12)
