"""Run a batch's tasks in worker processes so that nothing a task does can stop the others:
a task over its time limit is killed with its worker, a worker that dies (killed, out of
memory, a crash in compiled code) becomes that task's failure and is replaced, and an
interrupt of the parent (SIGINT, SIGTERM: any exception) kills every worker before it
propagates. Workers are forked, so they inherit the compiled estimator loops.
The same on a Dask cluster, as far as Dask allows.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any, TypeVar

from slipcli.errors import ConfigError

Task = TypeVar("Task")
Result = dict[str, Any]
Failed = Callable[[Any, str], Result]  # (task, message) -> the task's error row


def _serve(fn: Callable[[Any], Result], conn: Connection) -> None:
    """A worker: tasks in, results out, until told to stop (None) or the parent is gone."""
    # The parent decides when workers stop: a Ctrl-C reaches the whole process group,
    # and the parent kills its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        conn.send(fn(task))


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"worker died ({name}); the run was lost"
    return f"worker exited with code {exitcode} before reporting; the run was lost"


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    index: int | None = None  # the task it is running
    started: float = 0.0


def run_local(
    fn: Callable[[Any], Result],
    tasks: Sequence[Any],
    workers: int,
    timeout_s: float | None,
    failed: Failed,
    progress: Callable[[int], None] = lambda _: None,
) -> list[Result]:
    """`fn(task)` for every task of `tasks` in at most `workers` processes at once; results in
    order.

    A worker runs one task at a time and keeps its warm caches for the next (a fresh
    process per run made a batch about 30 % slower: matplotlib and numba first calls); one
    that dies or overruns `timeout_s` is killed, its task becomes `failed(task, why)`, and a
    fresh worker takes its place. `fn` must not raise (a raise is reported like a death).
    `progress(done)` is called as results come in.
    """
    context = multiprocessing.get_context("fork")
    results: list[Result | None] = [None] * len(tasks)
    waiting = deque(range(len(tasks)))
    pool: list[_Worker] = []

    def spawn() -> _Worker:
        here, there = context.Pipe()
        proc = context.Process(target=_serve, args=(fn, there), daemon=True)
        proc.start()
        there.close()  # the worker holds the only other end: its death is an EOF
        worker = _Worker(proc, here)
        pool.append(worker)
        return worker

    def retire(worker: _Worker) -> None:
        worker.proc.kill()
        worker.proc.join()
        worker.conn.close()
        pool.remove(worker)

    def finish(worker: _Worker, result: Result) -> None:
        results[worker.index] = result
        worker.index = None
        progress(1)

    try:
        while waiting or any(w.index is not None for w in pool):
            while waiting and (any(w.index is None for w in pool) or len(pool) < max(1, workers)):
                idle = [w for w in pool if w.index is None]
                worker = idle[0] if idle else spawn()
                index = waiting.popleft()
                try:
                    worker.conn.send(tasks[index])
                except OSError:  # it died while idle: the task goes to another worker
                    waiting.appendleft(index)
                    retire(worker)
                    continue
                worker.index, worker.started = index, time.monotonic()
            busy = [w for w in pool if w.index is not None]
            limit = None
            if timeout_s is not None:
                first = min(w.started for w in busy)
                limit = max(0.0, first + timeout_s - time.monotonic())
            ready = wait([w.conn for w in busy], timeout=limit)
            for worker in [w for w in busy if w.conn in ready]:
                try:
                    result = worker.conn.recv()
                except (EOFError, OSError):
                    worker.proc.join()
                    result = failed(tasks[worker.index], _death(worker.proc.exitcode))
                    finish(worker, result)
                    retire(worker)
                    continue
                finish(worker, result)
            if timeout_s is not None:
                now = time.monotonic()
                for worker in [w for w in busy if w.index is not None]:
                    if now - worker.started >= timeout_s:
                        message = f"timed out after {timeout_s:g} s; the run was stopped"
                        finish(worker, failed(tasks[worker.index], message))
                        retire(worker)
    finally:
        for worker in list(pool):  # idle ones hold nothing; busy ones: interrupted
            retire(worker)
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
    """The same as `run_local` on the Dask cluster of `client`: `fn(task)` for every task of
    `tasks`, `failed(task, why)` for one that fails or overruns `timeout_s`, `progress(done)`
    as results come in. Its time limit counts from when the batch starts waiting for that
    task (Dask does not say when a task started).
    """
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
