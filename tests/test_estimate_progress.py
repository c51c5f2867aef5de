"""`slipcli estimate`'s stage bar: shown only for a long log on a terminal, one step per
finished stage, labelled with the stage running."""

from __future__ import annotations

from slipcli.cli import main_estimate as cli_module


class _Bar:
    """click.progressbar's stand-in: records its length, labels and steps."""

    made: list[_Bar] = []

    def __init__(self, length, label, file):
        self.length, self.label, self.steps, self.labels = length, label, [], []
        _Bar.made.append(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.closed = True

    def update(self, n):
        self.steps.append(n)
        self.labels.append(self.label)


def test_a_long_log_on_a_terminal_gets_a_bar_of_its_stages(tmp_path, monkeypatch):
    log = tmp_path / "run.csv"
    log.write_text("t\n" + "0\n" * 50)  # 102 bytes
    monkeypatch.setattr(cli_module.click, "progressbar", _Bar)
    monkeypatch.setattr(cli_module, "LONG_LOG_BYTES", 100)
    monkeypatch.setattr(cli_module.sys.stderr, "isatty", lambda: True, raising=False)
    _Bar.made = []
    with cli_module._progress(log) as stage:
        for name in ("reading", "estimating", "evaluating"):
            stage(name)
    (bar,) = _Bar.made
    assert bar.length == 5 and bar.closed
    assert bar.steps == [0, 1, 1]  # the bar counts finished stages
    assert bar.labels == ["reading", "estimating", "evaluating"]


def test_no_bar_for_a_short_log_or_off_a_terminal(tmp_path, monkeypatch):
    log = tmp_path / "run.csv"
    log.write_text("t\n" + "0\n" * 50)
    monkeypatch.setattr(cli_module.click, "progressbar", _Bar)
    _Bar.made = []
    monkeypatch.setattr(cli_module.sys.stderr, "isatty", lambda: True, raising=False)
    with cli_module._progress(log) as stage:  # 102 bytes < 20 MB
        stage("reading")
    monkeypatch.setattr(cli_module, "LONG_LOG_BYTES", 100)
    monkeypatch.setattr(cli_module.sys.stderr, "isatty", lambda: False, raising=False)
    with cli_module._progress(log) as stage:  # long, but piped
        stage("reading")
    with cli_module._progress(tmp_path / "missing.csv") as stage:  # not a file: no size
        stage("reading")
    assert _Bar.made == []
