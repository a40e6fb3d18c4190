"""Cache files written whole or not at all (write, then rename), readable by every user who shares the cache."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

TEMP_PREFIX = ".tmp-"  # a file or folder being written: TEMP_PREFIX, the writing process's id, '-', anything
STALE_TEMP_S = 86_400  # one of a process this host cannot see (another host sharing the folder) is left this long
CACHE_FILE_MODE = 0o644  # as open() makes it under the usual umask: a CLI and a server run by two users share fits


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write `arrays` to `path` (.npz) so that a concurrent reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # (mode 0600: opened to its readers below; named by its process, for discard_abandoned)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{TEMP_PREFIX}{os.getpid()}-", suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.chmod(tmp, CACHE_FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def abandoned(path: Path) -> bool:
    """Whether `path`, named TEMP_PREFIX + a process id + '-', is left by a write that never finished: its process
    has gone, or it is older than STALE_TEMP_S (named without a process, or by one on another host)."""
    pid = path.name[len(TEMP_PREFIX):].partition("-")[0]
    if pid.isdigit() and int(pid) != os.getpid():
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
