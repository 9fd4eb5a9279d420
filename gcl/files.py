"""Crash-safe files and folders: every writer goes through a temporary name and an atomic rename,
so a kill at any moment leaves the old file (or none) or the new one, never a torn one."""

from __future__ import annotations

import dataclasses
import enum
import errno
import functools
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gcl.console import log
from gcl.errors import UserError, check_terminated, fault_point


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: paths and enum members as strings, numpy scalars and arrays as
    Python numbers and lists, tuples as lists, mappings and dataclass instances as dicts with string keys."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, enum.Enum):  # a registry's member (gcl.splits.Split): its name
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return value


@contextmanager
def replacing(path: Path | str) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path`` to write; on success it replaces ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        check_terminated()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path | str, data: Any, *, sort_keys: bool = True) -> None:
    """Write ``jsonable(data)`` as indented JSON, fsynced, atomically."""
    with replacing(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(jsonable(data), fh, indent=2, sort_keys=sort_keys)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_json(path: Path | str) -> Any:
    """Read a JSON file; a missing or corrupt file is a one-line :class:`UserError` naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: invalid JSON: {exc.msg} at line {exc.lineno}") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: unreadable JSON ({exc})") from None


def write_arrays(path: Path | str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write named numpy arrays as one safetensors file (never a pickle), fsynced, atomically."""
    from safetensors.numpy import save_file

    with replacing(path) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())


def read_arrays(path: Path | str) -> dict[str, np.ndarray]:
    """Read a safetensors file into numpy arrays; a missing or corrupt file is a :class:`UserError`."""
    from safetensors.numpy import load_file

    try:
        return dict(load_file(str(path)))
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except Exception as exc:  # safetensors raises its own error types on a bad header
        raise UserError(f"{path}: unreadable safetensors ({exc})") from None


def fsync_dir(path: Path | str) -> None:
    """Make the renames inside folder ``path`` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# Staging: a folder is built as a hidden sibling of its target and renamed into place when
# complete. Every leftover of a run that died (kill -9, power loss) is recognisable by its name,
# ``.<target>.partial-<tag>`` (being built) or ``.<target>.old-<tag>`` (the artifact being
# replaced), and is removed by the next run on the same target. The per-target ``fcntl`` lock
# tells whether a live process holds it: a leftover is swept only under it. Lock files live in
# :func:`lock_dir`, never beside an output, and go when released.
STAGING_KINDS = ("partial", "old")
_TAG = re.compile(r"^[A-Za-z0-9_]+$")
LOCK_DIR_ENV = "GCL_LOCK_DIR"  # where the per-target lock files live (default: lock_dir())


def staging_path(target: Path | str, kind: str, tag: str) -> Path:
    """``.<name>.<kind>-<tag>`` beside ``target`` (``kind`` "partial" or "old", ``tag`` alphanumeric)."""
    target = Path(target)
    if kind not in STAGING_KINDS or not _TAG.match(tag):
        raise ValueError(f"staging_path: bad kind {kind!r} or tag {tag!r}")
    return target.parent / f".{target.name}.{kind}-{tag}"


def lock_dir() -> Path:
    """The folder of lock files: ``$GCL_LOCK_DIR``, else ``/tmp/gcl-locks-<uid>`` (one fixed place, so
    every process of the user on this machine finds the same lock whatever its ``TMPDIR``)."""
    folder = Path(os.environ.get(LOCK_DIR_ENV) or f"/tmp/gcl-locks-{os.getuid()}")
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    return folder


def lock_path(target: Path | str) -> Path:
    """The lock file of ``target``: named by the sha256 of its real path, in :func:`lock_dir`."""
    import hashlib

    target = Path(target)
    real = os.path.join(os.path.realpath(target.parent), target.name)
    return lock_dir() / f"{hashlib.sha256(real.encode()).hexdigest()[:32]}.lock"


def staging_owner(path: Path | str) -> tuple[str, str, str] | None:
    """(target name, kind, tag) of a staging leftover's name, or None if ``path`` is not one."""
    name = Path(path).name
    if not name.startswith("."):
        return None
    for kind in STAGING_KINDS:
        head, sep, tag = name[1:].rpartition(f".{kind}-")
        if sep and head and _TAG.match(tag):
            return head, kind, tag
    return None


def staging_leftovers(target: Path | str, kinds: tuple[str, ...] = STAGING_KINDS) -> list[Path]:
    """The staging folders (and stray files) of ``target`` of the given kinds, whoever made them."""
    target = Path(target)
    try:
        entries = list(target.parent.iterdir())
    except FileNotFoundError:
        return []
    out = []
    for p in entries:
        owner = staging_owner(p)
        if owner is not None and owner[0] == target.name and owner[1] in kinds:
            out.append(p)
    return sorted(out)


@contextmanager
def target_lock(target: Path | str, *, blocking: bool = True) -> Iterator[bool]:
    """Hold the exclusive ``fcntl`` lock of ``target`` (its parent must exist).

    Yields True once held; with ``blocking=False`` yields False at once if a live process holds
    it. The kernel drops the lock when its holder dies, however it dies. The holder removes the
    lock file before it lets go, so a process that locked the removed file retries on a new one.
    """
    import fcntl

    path = lock_path(target)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            yield False
            return
        try:
            current = os.stat(path).st_ino
        except FileNotFoundError:
            current = None
        if current == os.fstat(fd).st_ino:
            break
        os.close(fd)  # its holder removed it meanwhile: lock the file that is there now
    try:
        yield True
    finally:
        try:
            os.unlink(path)
        finally:
            os.close(fd)


_RENAME_EXCHANGE = 2  # renameat2's flag (linux/fs.h): swap two paths atomically
EXCHANGE = True  # use exchange_paths where it works (a test turns it off to try the two-rename path)


@functools.lru_cache(maxsize=1)
def _renameat2() -> Any:
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint)
    return fn


def exchange_paths(a: Path | str, b: Path | str) -> bool:
    """Swap ``a`` and ``b`` in one atomic step (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the system or file system cannot, nothing changed."""
    import ctypes

    fn = _renameat2() if EXCHANGE else None
    if fn is None:
        return False
    at_cwd = -100  # AT_FDCWD
    if fn(at_cwd, os.fsencode(a), at_cwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))



def replace_directory(new: Path | str, target: Path | str, aside: Path | str) -> None:
    """Put the complete folder ``new`` at ``target``, an existing artifact there replaced, so that a
    kill -9 at any moment leaves the old artifact or the new one at ``target`` (or, between the two
    renames where the system cannot swap, the old one at ``aside``, which :func:`recover_aside`
    puts back). ``aside`` is a staging name (an ``old`` leftover); it is removed at the end."""
    new, target, aside = Path(new), Path(target), Path(aside)
    remove_path(aside)
    if exchange_paths(new, target):  # target is the new artifact now, ``new`` the old one
        fault_point("replace:swapped")
        os.rename(new, aside)
    else:
        os.rename(target, aside)
        fault_point("replace:aside")
        os.rename(new, target)
    fsync_dir(target.parent)
    fault_point("replace:installed")
    remove_path(aside)


def recover_aside(target: Path | str, marker: str) -> Path | None:
    """Where ``target`` is missing and a replacement's ``old`` leftover of it holding the file
    ``marker`` exists (a run killed between the two renames of :func:`replace_directory`), rename it
    back; the caller holds :func:`target_lock`. Returns what was restored."""
    target = Path(target)
    if target.exists() or target.is_symlink():
        return None
    olds = [p for p in staging_leftovers(target, ("old",))
            if p.is_dir() and not p.is_symlink() and (p / marker).is_file()]
    if not olds:
        return None
    newest = max(olds, key=lambda p: p.stat().st_mtime)
    os.rename(newest, target)
    log(f"recovered: {target} (an interrupted replacement left it as {newest.name})")
    return newest


def remove_path(path: Path | str) -> None:
    """Remove a folder, file or link; missing is fine."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _lock_folder(path: Path, *, blocking: bool) -> int | None:
    """An fd holding the ``fcntl`` lock of folder ``path`` itself, or None if a live process holds it
    (``blocking=False``) or it is gone. :func:`staged_directory` holds its staging folder's lock."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except (FileNotFoundError, NotADirectoryError):
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def sweep_leftovers(target: Path | str, *, kinds: tuple[str, ...] = STAGING_KINDS,
                    keep: Iterable[Path] = ()) -> list[Path]:
    """Remove the staging leftovers of ``target`` (of ``kinds``, except ``keep``). The caller holds
    :func:`target_lock` of ``target``; a staging folder whose own lock a live
    :func:`staged_directory` holds is skipped too. Returns what was removed."""
    kept = {Path(p).absolute() for p in keep}
    removed = []
    for p in staging_leftovers(target, kinds):
        if p.absolute() in kept:
            continue
        if p.is_dir() and not p.is_symlink():
            fd = _lock_folder(p, blocking=False)
            if fd is None:
                continue
            try:
                shutil.rmtree(p, ignore_errors=True)
            finally:
                os.close(fd)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def sweep_orphans(target: Path | str, *, kinds: tuple[str, ...] = STAGING_KINDS) -> list[Path] | None:
    """Sweep ``target``'s leftovers if no live process holds its lock; None if one does. Without
    leftovers nothing is touched (no lock file is made)."""
    target = Path(target)
    if not staging_leftovers(target, kinds):
        return []
    with target_lock(target, blocking=False) as held:
        return sweep_leftovers(target, kinds=kinds) if held else None


@contextmanager
def staged_directory(root: Path | str) -> Iterator[Path]:
    """Yield a not-yet-existing folder to create and fill; it becomes ``root`` complete or not at all.

    The folder is built in a hidden ``.<root>.partial-<random>`` sibling, whose own ``fcntl`` lock
    is held meanwhile, and renamed to ``root`` on success; what earlier, dead runs left beside
    ``root`` is swept first (:func:`sweep_orphans`). On any exception what was written is removed
    and ``root`` does not exist.
    """
    root = Path(root)
    if root.exists():
        raise UserError(f"{root}: output exists already")
    root.parent.mkdir(parents=True, exist_ok=True)
    sweep_orphans(root)
    area = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    fd = _lock_folder(area, blocking=True)
    try:
        target = area / root.name
        yield target
        if not target.is_dir():
            raise RuntimeError(f"staging for {root} produced no directory")
        check_terminated()
        target.rename(root)
    finally:
        shutil.rmtree(area, ignore_errors=True)
        if fd is not None:
            os.close(fd)
