"""A command's output file is written whole or not at all: to a temporary file beside it, then renamed."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def write_output(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path`, replacing it only once all of it is written; OSError names what failed
    (a missing folder, a full disk, a directory in the way)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name[:40]}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a plain open() would have made it
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cannot_write(command: str, path, error: OSError) -> int:
    """One line on stderr for a failed write; exit status 2."""
    print(f"stopy {command}: cannot write {path}: {error.strerror or error}", file=sys.stderr)
    return 2
