"""The temporary files being written now and the outputs renamed into place, so that the command
can end at any moment (Ctrl-C) leaving no temporary file behind and naming what it wrote. This
is the process's state, as its signals are; it imports only the standard library."""

import contextlib
import os
import pathlib
import tempfile
import threading

_LOCK = threading.Lock()
_TEMPORARY: set[str] = set()
_RECORDS: list[list[str]] = []  # the lists that `recorded` blocks collect renamed outputs into


def begin(path: pathlib.Path) -> str:
    """A new empty file beside `path`, to be renamed onto it by `finish`."""
    with _LOCK:
        descriptor, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        os.close(descriptor)
        _TEMPORARY.add(temporary)
    return temporary


def finish(temporary: str, path: pathlib.Path, output: bool = True) -> None:
    """Rename `temporary` onto `path`, in one step with the records (of an `output`: not of a
    cache's file)."""
    with _LOCK:
        os.replace(temporary, path)
        _TEMPORARY.discard(temporary)
        for record in _RECORDS if output else ():
            record.append(str(path))


def abandon(temporary: str) -> None:
    with _LOCK:
        pathlib.Path(temporary).unlink(missing_ok=True)
        _TEMPORARY.discard(temporary)


@contextlib.contextmanager
def recorded():
    """A list of the outputs renamed into place inside the block, in order."""
    record: list[str] = []
    with _LOCK:
        _RECORDS.append(record)
    try:
        yield record
    finally:
        with _LOCK:
            _RECORDS.remove(record)


def stop() -> None:
    """Hold every write off for good (the process is ending) and remove the temporary files: what
    is left is each output's old file or its new one, whole."""
    _LOCK.acquire()
    for temporary in _TEMPORARY:
        pathlib.Path(temporary).unlink(missing_ok=True)


def append(path: pathlib.Path, data: bytes) -> None:
    """Append `data` (whole lines) to `path`, in one step with the records, as `finish` renames:
    a Ctrl-C leaves the file with all of it or none of it."""
    with _LOCK:
        with path.open("ab") as file:
            file.write(data)
        for record in _RECORDS:
            if str(path) not in record:
                record.append(str(path))
