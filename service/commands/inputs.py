"""A command's input files: regular files only, so a FIFO or a device never blocks a command or runs on forever."""

from __future__ import annotations

import errno
import os
import stat


def read_input(path: str | os.PathLike, limit: int | None = None) -> bytes:
    """The bytes of the regular file at `path` (at most `limit` + 1 of them, so a caller sees it is over);
    OSError for anything else, e.g. 'not a regular file' for a FIFO, a device or a folder."""
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise OSError(errno.EINVAL, "not a regular file", os.fspath(path))
    with open(path, "rb") as fh:
        return fh.read() if limit is None else fh.read(limit + 1)
