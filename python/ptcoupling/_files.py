"""Files written atomically: the one way the package replaces a file."""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Any, Iterator, Optional


@contextlib.contextmanager
def replaced_atomically(path: Any) -> Iterator[str]:
    """A temporary file name in ``path``'s folder, for the caller to write; when the block ends
    without an error the file is flushed to disk and replaces ``path`` (``os.replace``, atomic on
    one filesystem), else it is removed. A crash, a full disk or an interrupt never leaves
    ``path`` half-written, and never destroys a good file already there.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with replaced_atomically(target) as tmp:
    ...     _ = pathlib.Path(tmp).write_text("done")
    >>> target.read_text()
    'done'
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_bytes_atomically(path: Any, data: bytes) -> None:
    """Writes ``data`` to ``path`` through :func:`replaced_atomically`."""
    with replaced_atomically(path) as tmp, open(tmp, "wb") as handle:
        handle.write(data)


def write_text_atomically(path: Any, text: str) -> None:
    """Writes ``text`` (UTF-8, newlines as given) to ``path`` through :func:`replaced_atomically`."""
    write_bytes_atomically(path, text.encode("utf-8"))


def file_problem(path: Any) -> Optional[str]:
    """Why ``path`` cannot be read as a file: None for a regular file, else "does not exist",
    "is a folder, not a file" or "is not a regular file" (a device, a pipe, a socket)."""
    p = os.fspath(path)
    if os.path.isfile(p):
        return None
    if os.path.isdir(p):
        return "is a folder, not a file"
    if os.path.exists(p):
        return "is not a regular file"
    return "does not exist"
