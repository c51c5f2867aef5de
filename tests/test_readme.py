"""The README as a new user reads it (issue 17): its command table is the CLI's (every
command, option and choice), and its block of examples runs as written."""

from __future__ import annotations

import json
from pathlib import Path

# ---- the README: its command table is the CLI's, and its examples run as written ---------

README = Path(__file__).resolve().parents[1] / "README.md"
# Choices the table leaves out on purpose: tune-fdr refuses kalman and smoothed (the README
# says why).
UNDOCUMENTED_CHOICES = {("tune-fdr", "method"): {"kalman", "smoothed"}}


def _commands():
    import click

    from slipcli.cli import cli

    def walk(cmd, prefix):
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                yield from walk(sub, [*prefix, name])
        else:
            yield " ".join(prefix), cmd

    return list(walk(cli, []))


def test_readme_command_table_lists_every_command_option_and_choice():
    import re

    import click

    rows = {}
    for line in README.read_text().splitlines():
        found = re.match(r"\| `slipcli ([a-z-]+(?: show| check)?)\b([^`]*)` \|", line)
        if found:
            rows.setdefault(found.group(1), found.group(2).replace("\\|", "|"))  # the table: first
    for name, cmd in _commands():
        assert name in rows, f"README command table has no row for `slipcli {name}`"
        for param in cmd.params:
            if not isinstance(param, click.Option):
                continue
            long = [o for o in param.opts if o.startswith("--") and o != "--help"]
            assert all(re.search(rf"{o}\b", rows[name]) for o in long), (name, long)
            if isinstance(param.type, click.Choice):
                left_out = UNDOCUMENTED_CHOICES.get((name, param.name), set())
                missing = [c for c in param.type.choices if c not in left_out]
                missing = [c for c in missing if not re.search(rf"[ |]{c}\b", rows[name])]
                assert not missing, (name, param.name, missing)


def _readme_examples() -> list[str]:
    text = README.read_text()
    start = text.index("Examples, one per command")
    block = text[start:].split("```\n", 2)[1]
    return [line for line in block.splitlines() if line.strip()]


def test_readme_examples_cover_every_command():
    names = [name for name, _ in _commands()]
    examples = _readme_examples()
    for name in names:
        assert any(line.startswith(f"slipcli {name} ") for line in examples), name


def test_readme_examples_run_as_written(tmp_path, monkeypatch):
    """Each line of the README's example block, in a copy of this folder's sample_logs (in
    this process, through click, a `> FILE` redirect done here); each must succeed and
    write what it names."""
    import shlex
    import shutil

    from click.testing import CliRunner
    from conftest import SAMPLE_LOGS

    from slipcli.cli import cli

    shutil.copytree(SAMPLE_LOGS, tmp_path / "sample_logs")
    (tmp_path / "results").mkdir()
    monkeypatch.chdir(tmp_path)
    for line in _readme_examples():
        words = shlex.split(line)
        assert words[0] == "slipcli", line
        redirect = words[words.index(">") + 1] if ">" in words else None
        args = words[1 : words.index(">")] if redirect else words[1:]
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0, (line, result.output[-800:], result.exception)
        if redirect:
            Path(redirect).write_text(result.output)
    results = tmp_path / "results"
    for name in ("paper/report.md", "paper-tum/truth.tum", "sg/trajectory.parquet",
                 "long.json", "sim/report.json", "sim-result.mcap", "tuned.yaml",
                 "batch/summary.png", "my_robot.yaml"):  # fmt: skip
        assert (results / name).exists(), name
    assert json.loads((results / "long.json").read_text())["method"] == "kalman"
