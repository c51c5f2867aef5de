"""`slipcli batch`: every run in a folder through the `estimate` pipeline, one summary, CI gates.

Runs go to worker processes (or a Dask cluster) one each; a broken, hung or killed run
becomes an error row and never stops the batch. Rows come back in the order of discovery.

One module per job: `discovery.py` (which runs), `run.py` (running them, `run_batch`),
`summary.py` (rows, aggregates, Markdown, JUnit), `gates.py` (`--fail-if`, `--baseline`).
"""

from __future__ import annotations

from slipcli.batch.discovery import Job, discover, make_jobs, robot_for
from slipcli.batch.gates import Gate, apply_checks, load_baseline, parse_gate
from slipcli.batch.run import BatchResult, execute, run_batch, run_job
from slipcli.batch.summary import COLUMNS, METRICS, aggregates, junit_xml, summary_markdown

__all__ = [
    "COLUMNS",
    "METRICS",
    "BatchResult",
    "Gate",
    "Job",
    "aggregates",
    "apply_checks",
    "discover",
    "execute",
    "junit_xml",
    "load_baseline",
    "make_jobs",
    "parse_gate",
    "robot_for",
    "run_batch",
    "run_job",
    "summary_markdown",
]
