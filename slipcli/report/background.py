"""Work beside the main thread: an output written on a thread while the caller goes on.

The caller waits for it before its output folder is swapped in or discarded, so a failure or
Ctrl-C never leaves a writer writing into a removed (or renamed) folder.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator


class Stopped(Exception):
    """A background write ended early because its caller asked it to (`stop` was set)."""


def check_stop(stop: threading.Event | None) -> None:
    """Raise `Stopped` once `stop` (if any) is set."""
    if stop is not None and stop.is_set():
        raise Stopped


@contextlib.contextmanager
def in_background(work: Callable[[threading.Event], None]) -> Iterator[None]:
    """Run `work(stop)` on a thread while the block runs; the block's end waits for it and
    raises what `work` raised. If the block fails (or is interrupted), `stop` is set and the
    thread waited for before the failure goes on, so that the caller's clean-up (an
    atomic_dir's) never races a writer still writing.

    work: writes an output; should return soon after `stop` is set (raising `Stopped`).
    """
    stop = threading.Event()
    failed: list[BaseException] = []

    def run() -> None:
        try:
            work(stop)
        except BaseException as exc:  # noqa: BLE001 (handed to the caller's thread below)
            failed.append(exc)

    thread = threading.Thread(target=run, name="slipcli-writer", daemon=True)
    thread.start()
    try:
        yield
    except BaseException:
        stop.set()
        _join(thread, stop)
        raise
    _join(thread, stop)
    if failed and not isinstance(failed[0], Stopped):
        raise failed[0]


def _join(thread: threading.Thread, stop: threading.Event) -> None:
    """Wait for `thread`; an interrupt meanwhile sets `stop`, waits on, then goes on."""
    interrupt: BaseException | None = None
    while thread.is_alive():
        try:
            thread.join()
        except BaseException as exc:  # noqa: BLE001 (Ctrl-C while waiting: goes on below)
            stop.set()
            interrupt = exc
    if interrupt is not None:
        raise interrupt
