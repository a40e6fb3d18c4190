"""Cache files written whole or not at all (write, then rename), readable by every user who shares the cache."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

CACHE_FILE_MODE = 0o644  # as open() makes it under the usual umask: a CLI and a server run by two users share fits


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write `arrays` to `path` (.npz) so that a concurrent reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")  # (mode 0600: opened to its readers below)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.chmod(tmp, CACHE_FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
