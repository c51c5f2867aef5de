"""Output files, written atomically: tables (CSV, CSV.gz, Parquet), JSON and Markdown reports.

A result directory is built in a temporary sibling and renamed into place when complete, so
an interrupted or failed run leaves no partial report; a single file goes through a
temporary file. An output never touches an input, and `--force` replaces only what slipcli
wrote: a folder carrying the `.slipcli-output` marker that lists its files.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from slipcli import __version__
from slipcli.choices import PARQUET_SUFFIXES, TABLE_SUFFIXES, table_suffix
from slipcli.errors import OutputError, SlipError
from slipcli.report.background import check_stop
from slipcli.report.ledger import COMPLETED, LEFT_BEHIND

TABLE_FORMATS = TABLE_SUFFIXES  # what logs.table reads (slipcli.choices)


def table_format(path: Path) -> str:
    """The table type of `path` by its name, one of TABLE_FORMATS (else OutputError)."""
    suffix = table_suffix(path.name)
    if suffix is not None:
        return suffix
    raise OutputError(f"{path}: unknown table type; use one of {', '.join(TABLE_FORMATS)}")


def write_table(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write named columns to `path` (type from its name); NaN becomes an empty CSV cell.

    columns: by name [units in the names].
    """
    kind = table_format(path)
    table = _arrow_table(columns)
    if kind in PARQUET_SUFFIXES:
        import pyarrow.parquet as pq  # here: `info` and CSV runs do without it (20-30 ms)

        pq.write_table(table, path, compression="zstd")
    elif kind == ".csv.gz":
        with pa.CompressedOutputStream(str(path), "gzip") as stream:
            pacsv.write_csv(table, stream)
    else:
        pacsv.write_csv(table, str(path))


def write_csv_parts(
    parts: Iterable[dict[str, np.ndarray]], path: Path, stop: threading.Event | None = None
) -> None:
    """Write consecutive row ranges `parts` to the CSV file `path` as one table: the text
    `write_table` writes of them joined.

    parts: each a dict of named columns [units in the names], the same names and types in
    each. stop: once set, writing ends before the next part with `background.Stopped` (for
    a writer on a thread whose caller failed meanwhile and discards the file).

    For tables made on the fly: only one part's columns are held at a time (an hour's
    trajectory made whole is 0.5 GB of new memory, whose page faults cost more CPU than the
    numbers it holds).
    """
    writer = None
    try:
        for columns in parts:
            check_stop(stop)
            table = _arrow_table(columns)
            if writer is None:
                writer = pacsv.CSVWriter(str(path), table.schema)
            writer.write_table(table)
    finally:
        if writer is not None:
            writer.close()


def _arrow_table(columns: dict[str, np.ndarray]) -> pa.Table:
    return pa.table({k: _arrow_column(v) for k, v in columns.items()})


def _arrow_column(values: np.ndarray) -> pa.Array:
    """`values` as an Arrow column, NaN as null: what `pa.array(values, from_pandas=True)`
    gives. Numbers go in through their buffers (no copy): `pa.array` imports pandas for its
    type checks, 0.25-0.3 s CPU, most of a short run's writing.
    """
    values = np.asarray(values)
    if values.dtype.kind not in "fiu" or not values.dtype.isnative:
        return pa.array(values, from_pandas=True)
    values = np.ascontiguousarray(values)
    validity = None
    if values.dtype.kind == "f":
        nan = np.isnan(values)
        if nan.any():  # Arrow's validity bitmap: bit i set where value i is valid
            validity = pa.py_buffer(np.packbits(~nan, bitorder="little"))
    dtype = pa.from_numpy_dtype(values.dtype)
    return pa.Array.from_buffers(dtype, values.size, [validity, pa.py_buffer(values)])


def _clean(value: Any) -> Any:
    """JSON has no NaN: write null."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def to_json(report: dict[str, Any]) -> str:
    """`report` as indented JSON text (NaN and infinities as null, numpy values as numbers)."""
    return json.dumps(_clean(report), indent=2) + "\n"


def _umask_mode(mode: int) -> int:
    """`mode` less the process umask, as a plain open() or mkdir() would give."""
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


# What this process finished and what it could not clean up: the CLI reports both after an
# interrupt, so its message tells the truth about what was left.

# A folder slipcli wrote carries this file, listing every file slipcli put there; --force
# replaces only such a folder, and only when it holds nothing else.
MARKER = ".slipcli-output"

# Errors of the disk rather than of the data: reported as an OutputError naming the output.
_DISK_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}


def _is_disk_error(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and not isinstance(exc, SlipError) and exc.errno in _DISK_ERRNOS


def _disk_message(target: Path, exc: OSError) -> str:
    return f"{target}: cannot write: {os.strerror(exc.errno)}; the unfinished output was removed"


def _listed_files(folder: Path) -> set[str] | None:
    """The files the marker in `folder` lists, or None without a readable marker."""
    try:
        files = json.loads((folder / MARKER).read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return set(files) if isinstance(files, list) else None


def _entries(folder: Path) -> Iterator[str]:
    """Every file, link and link-to-folder under `folder`, relative, in posix form."""
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        links = [d for d in dirs if (here / d).is_symlink()]
        for name in [*files, *links]:
            yield (here / name).relative_to(folder).as_posix()


def write_marker(folder: Path) -> None:
    """Mark `folder` as slipcli's, listing everything in it (called on the finished folder)."""
    files = sorted(e for e in _entries(folder) if e != MARKER)
    text = json.dumps({"written_by": f"slipcli {__version__}", "files": files}, indent=1)
    (folder / MARKER).write_text(text + "\n", encoding="utf-8")


def is_slipcli_output(folder: Path) -> bool:
    """Whether `folder` carries slipcli's output marker (it wrote the folder)."""
    return (folder / MARKER).is_file()


def _foreign_files(folder: Path) -> list[str] | None:
    """Files in `folder` slipcli did not write; None when the folder has no marker."""
    listed = _listed_files(folder)
    if listed is None:
        return None
    return [e for e in _entries(folder) if e != MARKER and e not in listed]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_target(
    target: Path, force: bool, inputs: Iterable[Path] = (), *, folder: bool = False
) -> None:
    """Refuse an output `target` that is, holds or lies above one of `inputs` (whatever
    `force`), an existing one without `force`, with `force` a folder slipcli did not write
    (or one holding files it did not write), and places that cannot be written. `folder`:
    the target is an output folder (else a file).
    """
    target = Path(target)
    kind = "folder" if folder else "file"
    if target.name in ("", ".", ".."):
        raise OutputError(
            f"{target}: is the current or a parent folder, not a name for an output {kind}"
        )
    if target.is_symlink():
        if not target.exists():
            raise OutputError(f"{target}: is a dangling symbolic link; remove it or choose another")
        raise OutputError(f"{target}: is a symbolic link; give the real {kind} instead")
    real = target.resolve()
    for given in inputs:
        source = Path(given).resolve()
        if real == source or _same_file(target, given):
            raise OutputError(f"{target}: is the input {given}; slipcli never writes over an input")
        if source.is_relative_to(real):
            raise OutputError(
                f"{target}: holds the input {given}; slipcli never replaces a folder with inputs"
            )
    if target.exists():
        if not force:
            raise OutputError(f"{target}: already exists; use --force to replace it")
        if folder != target.is_dir():
            raise OutputError(f"{target}: exists and is not a {kind}; not replacing it")
        if folder:
            foreign = _foreign_files(target)
            if foreign is None:
                raise OutputError(
                    f"{target}: exists and was not written by slipcli (no {MARKER} in it);"
                    " not replacing it"
                )
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise OutputError(
                    f"{target}: holds files slipcli did not write ({shown}); not replacing it"
                )
    parent = target.parent
    while not parent.exists() and not parent.is_symlink() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{target}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{target}: cannot write in {parent} (permission denied)")


def _make_parents(folder: Path) -> list[Path]:
    """Create missing folders up to `folder`; returns those created, deepest first."""
    missing = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    for made in reversed(missing):
        try:
            made.mkdir(exist_ok=True)
        except OSError as exc:
            _remove_empty(missing)
            raise OutputError(f"{made}: cannot create folder: {exc.strerror}") from None
    return missing


def _remove_empty(folders: list[Path]) -> None:
    for made in folders:
        with contextlib.suppress(OSError):
            made.rmdir()


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while an output is swapped into place (never half-swapped)."""
    if not hasattr(signal, "pthread_sigmask") or (
        threading.current_thread() is not threading.main_thread()
    ):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _swap_in_dir(tmp: Path, target: Path, force: bool, inputs: Iterable[Path]) -> None:
    old = None
    if force and target.exists():
        check_target(target, True, inputs, folder=True)  # it may have changed meanwhile
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
        os.replace(target, old / "previous")
    try:
        os.rename(tmp, target)  # fails on a folder another run finished meanwhile
    except OSError as exc:
        if old is not None:
            with contextlib.suppress(OSError):
                os.replace(old / "previous", target)
                old.rmdir()
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR, errno.EISDIR):
            raise OutputError(
                f"{target}: was created by another run meanwhile; not replacing it"
            ) from None
        raise OutputError(f"{target}: cannot move the output into place: {exc.strerror}") from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _discard(tmp: Path) -> None:
    if tmp.is_dir() and not tmp.is_symlink():
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            tmp.unlink()
    if tmp.exists() or tmp.is_symlink():
        LEFT_BEHIND.append(tmp)


@contextlib.contextmanager
def atomic_dir(target: Path, force: bool = False, inputs: Iterable[Path] = ()) -> Iterator[Path]:
    """Yield a temporary folder that becomes `target` (with its marker) only if the block
    completes; refused as `check_target` says (`force`, `inputs`). Missing parent folders
    are created (and removed again if the block fails). Two runs on one target: only one
    can succeed.
    """
    target = Path(target)
    inputs = list(inputs)
    check_target(target, force, inputs, folder=True)
    made = _make_parents(target.parent)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        _remove_empty(made)
        raise OutputError(f"{target}: cannot create output folder: {exc.strerror}") from None
    try:
        try:
            yield tmp
            write_marker(tmp)
        except OSError as exc:
            if not _is_disk_error(exc):
                raise
            raise OutputError(_disk_message(target, exc)) from None
        with _signals_held():
            os.chmod(tmp, _umask_mode(0o777))
            _swap_in_dir(tmp, target, force, inputs)
            COMPLETED.append(target)
    except BaseException:
        _discard(tmp)
        _remove_empty(made)
        raise


def _link_in_file(tmp: Path, target: Path, force: bool) -> None:
    if force:
        os.replace(tmp, target)
        return
    try:
        os.link(tmp, target)  # create-exclusive: fails if another run wrote it meanwhile
    except FileExistsError:
        raise OutputError(
            f"{target}: was created by another run meanwhile; not replacing it"
        ) from None
    except OSError:  # no hard links on this file system
        if target.exists():
            raise OutputError(f"{target}: already exists; use --force to replace it") from None
        os.replace(tmp, target)
        return
    tmp.unlink()


@contextlib.contextmanager
def atomic_file(target: Path, force: bool = False, inputs: Iterable[Path] = ()) -> Iterator[Path]:
    """Yield a temporary path (same suffix) that becomes `target` if the block completes;
    refused as `check_target` says (`force`, `inputs`).
    """
    target = Path(target)
    check_target(target, force, inputs)
    made = _make_parents(target.parent)
    suffix = "".join(target.suffixes[-2:]) if target.name.lower().endswith(".gz") else target.suffix
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    except OSError as exc:
        _remove_empty(made)
        raise OutputError(f"{target}: cannot create output file: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        try:
            yield tmp
        except OSError as exc:
            if not _is_disk_error(exc):
                raise
            raise OutputError(_disk_message(target, exc)) from None
        with _signals_held():
            os.chmod(tmp, _umask_mode(0o666))
            _link_in_file(tmp, target, force)
            COMPLETED.append(target)
    except BaseException:
        _discard(tmp)
        _remove_empty(made)
        raise
