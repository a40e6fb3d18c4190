"""The libraries a running service serves: loaded at start-up and kept in step with the library dir, thread-safe."""

# The library dir is the truth: a folder that appears there (imported by `stopy import`, or by another
# worker or container sharing the dir) is served on its first lookup, one that disappears stops being
# served, and one replaced under the same id is reloaded. A folder's identity is its inode, its library.json's
# and its clips folder's (a clip added, removed or renamed), so checking costs three stats per lookup.

from __future__ import annotations

import errno
import logging
import os
import re
import shutil
import stat
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from engine.cachefile import TEMP_PREFIX, abandoned, discard_abandoned, temp_prefix
from service.settings import Settings

log = logging.getLogger("stopy.service")

DEFAULT_ID = "default"


class PublishedAway(Exception):
    """A published library folder that another process deleted or replaced before it had loaded here."""


@dataclass(frozen=True)
class LoadFailure:
    """A library folder that could not be loaded, kept so /health can say why."""

    id: str
    path: str
    error: str


def _default_library(cache_dir: Path):
    from engine.procedural import default_library

    return default_library(cache_dir)


def _load_folder(folder: Path, cache_dir: Path):
    """A library folder, served only if it can walk (this service's one use of a library)."""
    from engine.feet import walking_problem
    from engine.library import Library, LibraryError

    library = Library.load(folder, cache_dir=cache_dir, library_id=folder.name)
    if (problem := walking_problem(library)) is not None:
        raise LibraryError(f"{folder}: {problem}")
    return library


class Registry:
    """Libraries by id (the built-in `default` plus one per folder of the library dir) and the failures."""

    def __init__(
        self,
        settings: Settings,
        *,
        default_factory: Callable[[Path], Any] = _default_library,
        folder_loader: Callable[[Path, Path], Any] = _load_folder,
    ) -> None:
        self.settings = settings
        self._default_factory = default_factory
        self._folder_loader = folder_loader
        self._lock = threading.RLock()
        self._libraries: dict[str, Any] = {}
        self._folders: dict[str, Path] = {}
        self._failures: dict[str, LoadFailure] = {}
        self._stamps: dict[str, tuple | None] = {}  # folder id -> identity of the folder as loaded (or failed)
        self._load_lock = threading.Lock()  # one folder load at a time (they are rare)
        self._publishing: set[str] = set()  # ids whose folders are being loaded by publish (not served yet)
        self._loaded = False

    # -- loading -------------------------------------------------------------------------------
    def load_all(self) -> None:
        """Load `default` and every library folder, once; a folder that fails is recorded, not raised."""
        with self._lock:
            if self._loaded:
                return
            self._loaded = True
        cache_dir = Path(self.settings.cache_dir)
        try:
            cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:  # (the server would not start) libraries load without it, fitted at each start
            log.warning("the interpolator cache folder %s cannot be made (%s): libraries are fitted as they load, "
                        "and not kept", cache_dir, error.strerror or error)
        discard_abandoned(cache_dir)
        if self.get(DEFAULT_ID) is None:
            try:
                self._put(DEFAULT_ID, self._default_factory(cache_dir), None)
            except Exception as error:  # the server still starts and says why on /health
                self._fail(DEFAULT_ID, "<built-in>", error)
        library_dir = Path(self.settings.library_dir)
        if not library_dir.is_dir():
            return
        for folder in sorted(library_dir.iterdir()):
            if folder.name.startswith(TEMP_PREFIX):
                if abandoned(folder):  # left by a write that never finished (a server starting took another's)
                    self._delete(folder)
            elif folder.is_dir() and not folder.name.startswith("."):
                self.load_folder(folder)

    def load_folder(self, folder: Path) -> Any | None:
        """Load one library folder and serve it under its folder name (replacing what was loaded from the
        same folder before); None (and a failure) if it breaks."""
        folder_id = folder.name
        stamp = _folder_stamp(folder)
        with self._lock:
            if folder_id in self._libraries and folder_id not in self._folders:
                self._fail(folder_id, str(folder), ValueError(f"library id {folder_id!r} is already taken"))
                return None
        try:
            library = self._folder_loader(folder, Path(self.settings.cache_dir))
        except Exception as error:
            with self._lock:
                self._drop(folder_id)
                self._stamps[folder_id] = stamp
            self._fail(folder_id, str(folder), error)
            return None
        self._put(folder_id, library, folder)
        with self._lock:
            self._stamps[folder_id] = stamp
        return library

    def sync(self, library_id: str, wait: bool = True) -> None:
        """Bring one folder library in line with the library dir: load it if it appeared or was replaced,
        stop serving it if it disappeared. The built-in and in-memory libraries are left alone, and so is one being
        published (its import loads it). Without `wait`, a folder is left as it was while another is loading."""
        if self.is_builtin(library_id) or not _is_folder_name(library_id):
            return
        with self._lock:
            if library_id in self._publishing:
                return
            if library_id in self._libraries and library_id not in self._folders:
                return  # served from memory (Registry.add)
            known = self._stamps.get(library_id, _UNSEEN)
        folder = Path(self.settings.library_dir) / library_id
        stamp = _folder_stamp(folder)
        if stamp == known or (stamp is None and known is _UNSEEN):
            return  # unchanged, or an id that never had a folder
        if not self._load_lock.acquire(blocking=wait):
            return
        try:
            stamp = _folder_stamp(folder)
            with self._lock:
                if library_id in self._publishing or stamp == self._stamps.get(library_id, _UNSEEN):
                    return  # being published, or another thread brought it in line meanwhile
                if stamp is None:  # deleted elsewhere
                    self._drop(library_id)
                    self._failures.pop(library_id, None)
                    return
            self.load_folder(folder)
        finally:
            self._load_lock.release()

    def refresh(self, wait: bool = True) -> None:
        """Sync every folder library, known or new (for listings); without `wait`, leave the ones another thread's
        load would hold up (a fit takes seconds: /health must answer at once)."""
        library_dir = Path(self.settings.library_dir)
        try:
            names = {p.name for p in library_dir.iterdir() if _is_folder_name(p.name) and p.is_dir()}
        except OSError:
            names = set()
        with self._lock:
            known = set(self._stamps)
        for library_id in sorted(names | known):
            self.sync(library_id, wait)

    def add(self, library_id: str, library: Any) -> None:
        """Serve an in-memory library (not written to the library dir) under `library_id`."""
        self._put(library_id, library, None)

    def _put(self, library_id: str, library: Any, folder: Path | None) -> None:
        with self._lock:
            self._libraries[library_id] = library
            if folder is not None:
                self._folders[library_id] = folder
            self._failures.pop(library_id, None)

    def _drop(self, library_id: str) -> None:
        """Forget a folder library (the lock is held)."""
        self._libraries.pop(library_id, None)
        self._folders.pop(library_id, None)
        self._stamps.pop(library_id, None)

    def _fail(self, library_id: str, path: str, error: BaseException) -> None:
        with self._lock:
            self._failures[library_id] = LoadFailure(library_id, path, f"{type(error).__name__}: {error}")

    # -- lookups -------------------------------------------------------------------------------
    def get(self, library_id: str) -> Any | None:
        self.sync(library_id)
        with self._lock:
            return self._libraries.get(library_id)

    def public(self, message: str) -> str:
        """`message` with the server's library folder paths cut down to the part inside a library (answers
        must not show where the server keeps its files)."""
        root = Path(self.settings.library_dir)
        for base in {str(root.resolve()), str(root)}:
            folder = re.escape(base.rstrip("/")) + r"/[^/\s:'\"]+"
            message = re.sub(folder + "/", "", message)  # a file inside: its path in the library
            message = re.sub(folder, "the library folder", message)
        return message

    def failure(self, library_id: str) -> LoadFailure | None:
        with self._lock:
            return self._failures.get(library_id)

    def ids(self) -> list[str]:
        with self._lock:
            return list(self._libraries)

    def taken(self) -> list[str]:
        """Every id in use: those served, and the library dir's folders (loaded yet or not, failed or not)."""
        try:
            folders = [p.name for p in Path(self.settings.library_dir).iterdir() if _is_folder_name(p.name)]
        except OSError:
            folders = []
        return sorted(set(self.ids()) | set(folders))

    def items(self) -> list[tuple[str, Any]]:
        with self._lock:
            return list(self._libraries.items())

    def failures(self) -> list[LoadFailure]:
        with self._lock:
            return list(self._failures.values())

    def is_builtin(self, library_id: str) -> bool:
        return library_id == DEFAULT_ID

    # -- writes ----------------------------------------------------------------------------------
    def temp_folder(self) -> Path:
        """A fresh hidden folder inside the library dir (same file system, so the final rename is atomic)."""
        library_dir = Path(self.settings.library_dir)
        library_dir.mkdir(parents=True, exist_ok=True)
        folder = library_dir / _temp_name()
        folder.mkdir()
        return folder

    def publish(self, library_id: str, staged: Path) -> Any:
        """Rename a fully written staged folder to `<library_dir>/<id>` and serve it; raises if it cannot load."""
        final = Path(self.settings.library_dir) / library_id
        with self._lock:
            if library_id in self._libraries or final.exists() or final.is_symlink():
                raise FileExistsError(library_id)
            try:
                os.rename(staged, final)
            except OSError as error:  # another process published the same id first
                if error.errno in (errno.EEXIST, errno.ENOTEMPTY):
                    raise FileExistsError(library_id) from error
                raise
            self._publishing.add(library_id)  # lookups meanwhile must not load (fit) it a second time
            published = _folder_stamp(final)
        try:
            library = self.load_folder(final)
            if library is None:
                with self._lock:
                    failure = self._failures.pop(library_id, None)
                    self._drop(library_id)
                if _folder_stamp(final) != published:  # deleted (or replaced) by another process while it loaded
                    raise PublishedAway(library_id)
                self._discard(final)
                raise ValueError(failure.error if failure else f"library {library_id!r} did not load")
            return library
        finally:
            with self._lock:
                self._publishing.discard(library_id)

    def remove(self, library_id: str) -> bool:
        """Stop serving an imported library and delete its folder (renamed away first, so it vanishes at once)."""
        self.sync(library_id)  # imported (or deleted) by another process since this one last looked
        with self._lock:
            folder = self._folders.get(library_id)
            library = self._libraries.get(library_id)
            failure = self._failures.get(library_id)
            if folder is None and failure is not None:
                folder = Path(failure.path)
            # out of the way before the lock goes: a delete racing this one finds no folder to load again; one
            # that cannot be moved (a read-only folder) raises here, and the library is served on
            trash = self._move_away(folder) if folder is not None else None
            self._drop(library_id)
            self._failures.pop(library_id, None)
            content = _content_hash(library)
            shared = any(_content_hash(other) == content for other in self._libraries.values())
        if trash is not None:
            self._delete(trash)
        if content and not shared:  # its fitted interpolator goes with it (one served twice keeps it)
            from engine.library import discard_cache

            discard_cache(self.settings.cache_dir, content)
        return library is not None or failure is not None

    def _discard(self, folder: Path) -> None:
        trash = self._move_away(folder)
        if trash is not None:
            self._delete(trash)

    @staticmethod
    def _move_away(folder: Path) -> Path | None:
        """Rename a library folder to a temporary name (so it vanishes at once); None if it is gone already."""
        trash = folder.with_name(_temp_name())
        try:
            os.rename(folder, trash)
        except FileNotFoundError:  # deleted by another process meanwhile
            return None
        return trash

    @staticmethod
    def _delete(trash: Path) -> None:
        if trash.is_symlink() or not trash.is_dir():  # a library linked in: the link goes, what it points at stays
            trash.unlink(missing_ok=True)
        else:
            shutil.rmtree(trash, ignore_errors=True)
            if trash.exists():  # (no longer served either way; what is left is said, not left unsaid)
                log.warning("a removed library's files could not all be deleted: %s is left", trash)

    @staticmethod
    def discard_staged(staged: Path) -> None:
        shutil.rmtree(staged, ignore_errors=True)


def _temp_name() -> str:
    """A temporary folder's name: it says which process writes it, so another one starting does not take it away."""
    return f"{temp_prefix()}{uuid.uuid4().hex}"


def squatter_problem(library_dir: Path, library_id: str) -> str | None:
    """What takes `library_id`'s place in `library_dir` that is no library folder (a file, a broken link), said;
    None where nothing does (an import there was a 500, or "exists already" where nothing is listed)."""
    entry = library_dir / library_id
    try:
        if entry.is_dir() or not (entry.is_symlink() or entry.exists()):
            return None
    except OSError:
        return None
    kind = "a broken link" if entry.is_symlink() and not entry.exists() else "a file"
    return f"the library folder holds {kind} named {library_id!r}, which is no library: remove it or pick another id"


def _content_hash(library) -> str | None:
    """The hash a library's interpolator is cached under (None: not a cached library)."""
    content_hash = getattr(library, "content_hash", None)
    return content_hash() if callable(content_hash) else None


_UNSEEN = object()  # a folder id never looked at (unlike None: looked at, and absent)


def _is_folder_name(name: str) -> bool:
    return bool(name) and not name.startswith(".") and not any(c in name for c in "/\\\0")


def _folder_stamp(folder: Path) -> tuple | None:
    """The identity of a library folder as it is now (None: no such folder)."""
    try:
        info = folder.stat()
    except (OSError, ValueError):  # ValueError: a name the file system cannot hold (a NUL byte)
        return None
    if not stat.S_ISDIR(info.st_mode):
        return None
    inner = []
    for name in ("library.json", "clips"):  # (clips: one put back, or taken away, by hand)
        try:
            entry = (folder / name).stat()
            inner.append((entry.st_ino, entry.st_mtime_ns, entry.st_size))
        except OSError:
            inner.append(None)
    return info.st_dev, info.st_ino, tuple(inner)
