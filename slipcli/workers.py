"""Run a batch's tasks in worker processes, one process per task, so that nothing a task
does can stop the others: a task over its time limit is killed, a worker that dies (killed,
out of memory, a crash in compiled code) becomes that task's failure, and an interrupt of
the parent (SIGINT, SIGTERM: any exception) kills every worker before it propagates.

Workers are forked, so they inherit the compiled estimator loops; a fork costs a few ms
against seconds per run. The same on a Dask cluster, as far as Dask allows.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any, TypeVar

from slipcli.errors import ConfigError

Task = TypeVar("Task")
Result = dict[str, Any]
Failed = Callable[[Any, str], Result]  # (task, message) -> the task's error row


def _child(fn: Callable[[Any], Result], task: Any, conn: Connection) -> None:
    # The parent decides when workers stop: a Ctrl-C reaches the whole process group,
    # and the parent kills its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    conn.send(fn(task))
    conn.close()


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"worker died ({name}); the run was lost"
    return f"worker exited with code {exitcode} before reporting; the run was lost"


def run_local(
    fn: Callable[[Any], Result],
    tasks: Sequence[Any],
    workers: int,
    timeout_s: float | None,
    failed: Failed,
    progress: Callable[[int], None] = lambda _: None,
) -> list[Result]:
    """`fn(task)` for every task in at most `workers` processes at once; results in order.

    `fn` must not raise (a raise is reported like a dead worker)."""
    context = multiprocessing.get_context("fork")
    results: list[Result | None] = [None] * len(tasks)
    waiting = deque(range(len(tasks)))
    running: dict[Connection, tuple[int, Any, float]] = {}

    def finish(conn: Connection, result: Result) -> None:
        index, proc, _ = running.pop(conn)
        conn.close()
        proc.join()
        results[index] = result
        progress(1)

    try:
        while waiting or running:
            while waiting and len(running) < max(1, workers):
                index = waiting.popleft()
                receive, send = context.Pipe(duplex=False)
                proc = context.Process(target=_child, args=(fn, tasks[index], send), daemon=True)
                proc.start()
                send.close()  # the worker holds the only write end: its death is an EOF
                running[receive] = (index, proc, time.monotonic())
            limit = None
            if timeout_s is not None:
                first = min(started for _, _, started in running.values())
                limit = max(0.0, first + timeout_s - time.monotonic())
            for conn in wait(list(running), timeout=limit):
                index, proc, _ = running[conn]
                try:
                    result = conn.recv()
                except (EOFError, OSError):
                    proc.join()
                    result = failed(tasks[index], _death(proc.exitcode))
                finish(conn, result)
            if timeout_s is not None:
                now = time.monotonic()
                for conn, (index, proc, started) in list(running.items()):
                    if now - started >= timeout_s:
                        proc.kill()
                        message = f"timed out after {timeout_s:g} s; the run was stopped"
                        finish(conn, failed(tasks[index], message))
    finally:
        for _, proc, _ in running.values():
            proc.kill()
        for conn, (_, proc, _) in running.items():
            proc.join()
            conn.close()
    return [r for r in results if r is not None]


CONNECT_TIMEOUT_S = 10.0


def connect(address: str) -> Any:
    """A Dask client on `address`; every failure is a ConfigError naming the address."""
    try:
        from dask.distributed import Client
        from distributed.comm.addressing import parse_address
        from distributed.comm.registry import get_backend
    except ImportError:
        raise ConfigError("--scheduler needs Dask: pip install 'slipcli[dask]'") from None
    try:  # checked first: a Client that fails on a bad address hangs on its way out
        get_backend(parse_address(address, strict=True)[0])
    except (ValueError, TypeError) as exc:
        raise ConfigError(
            f"--scheduler {address}: not a scheduler address ({exc}); e.g. tcp://host:8786"
        ) from None
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except Exception as exc:  # Dask raises OSError, TimeoutError, ...
        raise ConfigError(f"--scheduler {address}: cannot connect ({exc})") from None


def run_dask(
    client: Any,
    fn: Callable[[Any], Result],
    tasks: Sequence[Any],
    timeout_s: float | None,
    failed: Failed,
    progress: Callable[[int], None] = lambda _: None,
) -> list[Result]:
    """The same on a Dask cluster. Its time limit counts from when the batch starts
    waiting for that task (Dask does not say when a task started)."""
    futures = client.map(fn, list(tasks), pure=False)
    results = []
    try:
        for task, future in zip(tasks, futures, strict=True):
            try:
                results.append(future.result(timeout=timeout_s))
            except TimeoutError:
                future.cancel()
                results.append(
                    failed(task, f"timed out after {timeout_s:g} s; the run was stopped")
                )
            except Exception as exc:  # KilledWorker, a lost connection, ...
                results.append(failed(task, f"worker failed: {type(exc).__name__}: {exc}"))
            progress(1)
    finally:
        client.cancel(futures)
    return results
