"""A command's output (a file, or a library folder) is written whole or not at all: beside it, then renamed."""

from __future__ import annotations

import ctypes
import errno
import functools
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from engine.cachefile import temp_prefix


def write_output(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path`, replacing it only once all of it is written; OSError names what failed
    (a missing folder, a full disk, a directory in the way)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:40]}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        _usual_mode(Path(tmp), 0o666)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cannot_write(command: str, path, error: OSError) -> int:
    """One line on stderr for a failed write; exit status 2."""
    print(f"stopy {command}: cannot write {path}: {error.strerror or error}", file=sys.stderr)
    return 2


def _usual_mode(path: Path, mode: int) -> None:
    """`mode` less the umask, as a plain open() or mkdir() would have made it (mkstemp/mkdtemp make it private)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)


def write_folder(target: str | os.PathLike, fill: Callable[[Path], None], replace: bool = True) -> None:
    """Make folder `target` by `fill(staged)` on a staged folder beside it, then swap it in: what was at
    `target` is replaced whole, and left as it was if filling fails. With `replace` false a folder that is
    at `target` by then (another process put it there meanwhile) stays, and FileExistsError is raised."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    # named as the server names its own (engine.cachefile.temp_prefix): one left by a process killed meanwhile goes
    # when a server next starts
    staged = Path(tempfile.mkdtemp(prefix=f"{temp_prefix()}{target.name[:40]}.", dir=target.parent))
    try:
        fill(staged)
        _usual_mode(staged, 0o777)
        if not replace:
            try:  # a rename onto a folder with anything in it fails: the check and the write are one step
                os.rename(staged, target)
            except OSError as error:
                if error.errno in (errno.EEXIST, errno.ENOTEMPTY):
                    raise FileExistsError(errno.EEXIST, "exists", str(target)) from error
                raise
            return
        old = None
        if os.path.lexists(target) and exchange(staged, target):
            old = staged  # the two swapped in one step: `target` was never missing, even to a crash
        elif target.exists():
            old = target.with_name(f".{target.name[:40]}.old.{os.getpid()}")
            os.rename(target, old)
            os.rename(staged, target)
        else:
            os.rename(staged, target)
        if old is not None and (old.is_symlink() or not old.is_dir()):  # a file (or a link) was in the way
            old.unlink()
        elif old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staged, ignore_errors=True)


def exchange(a: Path, b: Path) -> bool:
    """Swap what two paths name in one step (Linux's renameat2 with RENAME_EXCHANGE); False where the system or
    its file system cannot, and the caller renames in two steps. (In two, a crash between them left the library
    replaced on the command line under a hidden name only, and a server said 404 for it in between.)"""
    call = getattr(_libc(), "renameat2", None)
    if call is None:
        return False
    if call(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(code, os.strerror(code), str(b))


_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


@functools.lru_cache(maxsize=1)
def _libc():
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None
