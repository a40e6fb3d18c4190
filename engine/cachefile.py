"""Cache files written whole or not at all (write, then rename), readable by every user who shares the cache."""

from __future__ import annotations

import functools
import hashlib
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

TEMP_PREFIX = ".tmp-"  # a file or folder being written: TEMP_PREFIX, its writer (writer_tag), '-', anything
STALE_TEMP_S = 86_400  # one of a writer this process cannot see (another host, another container) is left this long
CACHE_FILE_MODE = 0o644  # as open() makes it under the usual umask: a CLI and a server run by two users share fits


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write `arrays` to `path` (.npz) so that a concurrent reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # (mode 0600: opened to its readers below; named by its writer, for discard_abandoned)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(), suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.chmod(tmp, CACHE_FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@functools.lru_cache(maxsize=1)
def _where() -> str:
    """This host and process namespace: process ids mean something only within one (containers sharing a folder
    each number their own, and every host's first namespace is numbered alike)."""
    try:
        space = os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        space = 0
    return hashlib.sha256(f"{socket.gethostname()}/{space}".encode()).hexdigest()[:12]


def writer_tag() -> str:
    """Who writes a temporary file or folder: this process's id where it runs (abandoned reads it back)."""
    return f"{os.getpid()}.{_where()}"


def temp_prefix() -> str:
    """The start of the name of a temporary file or folder this process writes: TEMP_PREFIX, writer_tag(), '-'."""
    return f"{TEMP_PREFIX}{writer_tag()}-"


def abandoned(path: Path) -> bool:
    """Whether `path`, named TEMP_PREFIX + writer_tag() + '-', is left by a write that never finished: its writer
    ran here and has gone, or it is older than STALE_TEMP_S (written elsewhere, or named otherwise). (A writer in
    another container has an id that no process here has: taken for gone, its import in progress was removed.)"""
    pid, _, where = path.name[len(TEMP_PREFIX):].partition("-")[0].partition(".")
    if pid.isdigit() and where == _where() and int(pid) != os.getpid():
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass  # alive, another user's
    try:
        return time.time() - path.lstat().st_mtime > STALE_TEMP_S
    except OSError:
        return False


def discard_abandoned(folder: Path) -> None:
    """Remove the cache files in `folder` whose writing never finished (killed while it wrote: 31 MB each for
    `default`'s examples, left for good)."""
    try:
        leftovers = [p for p in Path(folder).glob(f"{TEMP_PREFIX}*.npz.tmp") if abandoned(p)]
    except OSError:
        return
    for p in leftovers:
        try:
            p.unlink()
        except OSError:
            pass
