"""Atomic file writes: write a hidden temporary file in the target's folder, then rename it
into place with :func:`os.replace`, so a reader sees the old file or the whole new one,
never half of it.

The temporary file is named ``.NAME.XXXXXXXX.tmp`` (NAME the target's file name), the name
``--resume`` recognises as left behind by a killed run
(:func:`pystanfldcrf.evaluation.records.remove_stale_temporaries`). When the writer raises,
the temporary file is removed and the target is left as it was. The finished file gets the
permissions of a normal new file under the current umask (``tempfile.mkstemp`` makes 0600).

Variants: :func:`atomic_path` (a path for a writer that opens files itself: ``savefig``,
``to_parquet``, a compiler), :func:`atomic_open` (an open file object), and
:func:`write_text`, :func:`write_bytes`, :func:`write_json` for whole contents.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from . import faults

__all__ = ["atomic_open", "atomic_path", "file_mode", "write_bytes", "write_json", "write_text"]

TEMP_SUFFIX = ".tmp"


def file_mode() -> int:
    """Permissions of a normal new file under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):   # not every file system lets a folder be opened
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, fsync: bool = False,
                make_parents: bool = False, before_replace: str | None = None,
                ) -> Iterator[Path]:
    """Yield the path of an empty hidden temporary file beside ``path``; when the block ends
    without an exception the temporary file replaces ``path``, otherwise it is removed.

    ``fsync`` flushes the file and its folder to disk before and after the rename;
    ``make_parents`` creates missing parent folders; ``before_replace`` names a
    :mod:`pystanfldcrf.faults` point passed between writing and renaming.
    """
    path = Path(path)
    folder = path.parent
    if make_parents:
        folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=TEMP_SUFFIX)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, file_mode())
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        if before_replace is not None:
            faults.point(before_replace)
        os.replace(tmp, path)
        if fsync:
            _fsync_folder(folder)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", *,
                encoding: str | None = None, newline: str | None = None,
                fsync: bool = False, make_parents: bool = False,
                before_replace: str | None = None) -> Iterator[IO[Any]]:
    """Open a hidden temporary file beside ``path`` for writing (``mode`` ``"w"`` or
    ``"wb"``); it replaces ``path`` when the block ends without an exception."""
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    if "b" not in mode and encoding is None:
        encoding = "utf-8"
    with atomic_path(path, fsync=fsync, make_parents=make_parents,
                     before_replace=before_replace) as tmp:
        with open(tmp, mode, encoding=encoding, newline=newline) as fh:
            yield fh


def write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8",
               **options: Any) -> Path:
    """Write ``text`` to ``path`` atomically; options as for :func:`atomic_path`."""
    with atomic_open(path, "w", encoding=encoding, **options) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike[str], data: bytes, **options: Any) -> Path:
    """Write ``data`` to ``path`` atomically; options as for :func:`atomic_path`."""
    with atomic_open(path, "wb", **options) as fh:
        fh.write(data)
    return Path(path)


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int | None = None,
               default: Any = None, allow_nan: bool = True, trailing_newline: bool = False,
               **options: Any) -> Path:
    """Serialise ``obj`` as JSON and write it to ``path`` atomically. The text is made
    before the temporary file is opened, so an object that cannot be serialised leaves no
    trace. Options as for :func:`atomic_path`."""
    text = json.dumps(obj, indent=indent, default=default, allow_nan=allow_nan)
    return write_text(path, text + ("\n" if trailing_newline else ""), **options)
