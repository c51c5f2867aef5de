"""CI gates: `--fail-if` expressions and regressions against a baseline summary.json."""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass
from pathlib import Path

from slipcli.batch.summary import METRICS, _num
from slipcli.errors import ConfigError
from slipcli.estimation.methods import Method

_OPS = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
}


@dataclass(frozen=True)
class Gate:
    text: str
    metric: str
    op: str
    value: float
    method: str | None = None  # 'kalman:rmse_m > 0.01' applies to kalman rows only

    def failed(self, row: dict) -> bool:
        """`--fail-if 'rmse_m > 0.05'` fails a run whose rmse_m is above 0.05, or missing; `row`
        is the run's summary row.
        """
        if self.method is not None and row["method"] != self.method:
            return False
        got = row.get(self.metric)
        missing = got is None or (isinstance(got, float) and math.isnan(got))
        return missing or _OPS[self.op](got, self.value)


def parse_gate(text: str) -> Gate:
    """A `--fail-if` gate from its `text`, `[METHOD:]METRIC OP NUMBER`; ConfigError naming the
    text otherwise.
    """
    match = re.fullmatch(
        r"\s*(?:([A-Za-z]+)\s*:)?\s*([a-z_]+)\s*(>=|<=|==|!=|>|<)\s*([-+0-9.eE]+)\s*", text
    )
    if not match:
        raise ConfigError(
            f"--fail-if '{text}': expected [METHOD:]METRIC OP NUMBER, e.g. 'rmse_m > 0.05'"
            " or 'kalman:improvement < 2'"
        )
    method, metric, op, value = match.groups()
    methods = [m.value for m in Method]
    if method is not None and method not in methods:
        raise ConfigError(
            f"--fail-if '{text}': unknown method '{method}'; methods are: {', '.join(methods)}"
        )
    if metric not in METRICS:
        raise ConfigError(
            f"--fail-if '{text}': unknown metric '{metric}'; metrics are: {', '.join(METRICS)}"
        )
    try:
        number = float(value)
    except ValueError:
        raise ConfigError(f"--fail-if '{text}': '{value}' is not a number") from None
    return Gate(text.strip(), metric, op, number, method)


def load_baseline(path: Path) -> dict[tuple[str, str], dict]:
    """The rows of the earlier summary.json at `path` by (run, method); ConfigError when it is
    missing, unreadable or not a slipcli summary.
    """
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        rows = {(r["run"], r["method"]): r for r in data["runs"]}
    except FileNotFoundError:
        raise ConfigError(f"--baseline {path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"--baseline {path}: cannot read: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError):
        raise ConfigError(f"--baseline {path}: not a slipcli summary.json") from None
    for (run, method), row in rows.items():
        for metric in ("rmse_m", "vo_drift_rmse_m"):
            value = row.get(metric)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if value is not None and not (number and math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"--baseline {path}: run {run!r} [{method}]: {metric} is {value!r},"
                    " expected a number >= 0 or null"
                )
    return rows


def apply_checks(
    rows: list[dict], gates: list[Gate], baseline: dict | None, tolerance: float
) -> None:
    """Mark `rows` that fail one of `gates` or regress against the `baseline` rows by more
    than `tolerance` [-, relative] in rmse_m or vo_drift_rmse_m (status 'fail').
    """
    for row in rows:
        if row["status"] != "ok":
            continue
        problems = [f"{g.text} (got {_num(row.get(g.metric))})" for g in gates if g.failed(row)]
        old = (baseline or {}).get((row["run"], row["method"]))
        if old:
            for metric in ("rmse_m", "vo_drift_rmse_m"):
                before, now = old.get(metric), row.get(metric)
                if before is not None and now is not None and now > before * (1 + tolerance) + 1e-4:
                    problems.append(
                        f"{metric} regressed: {_num(before)} -> {_num(now)}"
                        f" (tolerance {tolerance:.0%})"
                    )
        if problems:
            row["status"], row["message"] = "fail", "; ".join(problems)
