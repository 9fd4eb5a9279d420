"""The on-disk stage cache (docs/design.md §5 "Cache").

A stage is a function of its resolved settings and its inputs. Its key is the sha256 of the stage
name, the settings, the inputs' keys (an upstream artifact's manifest key) or content hashes (a user
file or folder), and the package version. An artifact is a directory holding ``manifest.json``.

Crash safety: the artifact is built in a hidden sibling ``.<name>.partial-<key16>`` and renamed into
place only when complete, so a crash or Ctrl-C never leaves a half artifact at the target. A
resumable stage (train) keeps its partial directory on failure so ``--resume`` can continue it; any
other stage removes it. Concurrency: an ``fcntl`` lock per target serialises builders, so two runs at
once build once and the second finds the first's artifact.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import os
import platform
import shutil
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gcl
from gcl.errors import UserError
from gcl.files import jsonable, log, read_json, write_json

MANIFEST = "manifest.json"
_CHUNK = 1 << 20


def read_manifest(path: Path) -> dict[str, Any] | None:
    """The manifest of an artifact directory, or None if there is none (or it is unreadable)."""
    try:
        manifest = read_json(Path(path) / MANIFEST)
    except UserError:
        return None
    return manifest if isinstance(manifest, dict) else None


def content_hash(path: Path) -> str:
    """Identity of an input: an artifact's manifest key, else the sha256 of its bytes.

    A folder hashes every file's relative path and bytes in sorted order; hidden partial
    directories and lock files of the cache are skipped.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file or directory")
    manifest = read_manifest(path) if path.is_dir() else None
    if manifest and isinstance(manifest.get("key"), str):
        return "artifact:" + manifest["key"]
    digest = hashlib.sha256()
    if path.is_file():
        _hash_file(path, digest)
        return "sha256:" + digest.hexdigest()
    for file in sorted(p for p in path.rglob("*") if p.is_file()):
        rel = file.relative_to(path)
        if any(part.startswith(".") and ".partial-" in part or part.endswith(".lock") for part in rel.parts):
            continue
        digest.update(str(rel.as_posix()).encode() + b"\0")
        _hash_file(file, digest)
    return "sha256:" + digest.hexdigest()


def _hash_file(path: Path, digest: "hashlib._Hash") -> None:
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the package's own source files: a code change within one version is a new key too."""
    root = Path(gcl.__file__).parent
    digest = hashlib.sha256()
    for file in sorted(root.rglob("*")):
        if file.is_file() and file.suffix in (".py", ".xml", ".toml") and "__pycache__" not in file.parts:
            digest.update(file.relative_to(root).as_posix().encode() + b"\0")
            _hash_file(file, digest)
    return digest.hexdigest()


@dataclass(frozen=True)
class StageSpec:
    """What a stage is computed from: its name, resolved settings and named input paths."""

    name: str
    settings: Mapping[str, Any]
    inputs: Mapping[str, Path] = field(default_factory=dict)

    def input_hashes(self) -> dict[str, str]:
        return {k: content_hash(Path(p)) for k, p in sorted(self.inputs.items())}

    def key(self) -> str:
        """sha256 of stage name, settings, input identities, package version and code fingerprint."""
        payload = {
            "stage": self.name,
            "settings": jsonable(dict(self.settings)),
            "inputs": self.input_hashes(),
            "version": gcl.__version__,
            "code": code_fingerprint(),
        }
        blob = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()


@dataclass(frozen=True)
class StageResult:
    path: Path
    key: str
    cached: bool
    manifest: dict[str, Any]

    @property
    def summary(self) -> dict[str, Any]:
        return dict(self.manifest.get("summary") or {})


@contextlib.contextmanager
def _locked(target: Path) -> Iterator[None]:
    lock_path = target.parent / f".{target.name}.lock"
    with open(lock_path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"gcl-pipeline": gcl.__version__, "gcl-code": code_fingerprint()[:16],
           "python": platform.python_version()}
    for dist in ("lerobot", "robosuite", "mujoco", "torch", "numpy", "rosbags", "h5py"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return out


def partial_dir(target: Path, key: str) -> Path:
    """Where a stage with this key builds before its artifact is renamed to ``target``."""
    return target.parent / f".{target.name}.partial-{key[:16]}"


def run_stage(
    spec: StageSpec,
    target: Path,
    build: Callable[[Path], Mapping[str, Any] | None],
    *,
    force: bool = False,
    resume: bool = False,
    resumable: bool = False,
    log: Callable[[str], None] = log,
) -> StageResult:
    """Build ``spec`` into ``target`` unless an artifact with the same key is already there.

    ``build(work_dir)`` must create ``work_dir`` (it does not exist unless resuming) and fill it;
    it returns a summary stored in the manifest. ``target`` existing with another key (or none) is
    refused unless ``force``; with ``force`` the old artifact is swapped out only once the new one
    is complete. ``resumable`` stages keep their partial directory on failure; ``resume`` continues
    from it instead of starting afresh.
    """
    target = Path(target).absolute()
    key = spec.key()
    target.parent.mkdir(parents=True, exist_ok=True)
    with _locked(target):
        existing = read_manifest(target) if target.is_dir() else None
        if target.exists() and not force:
            if existing is not None and existing.get("key") == key and existing.get("stage") == spec.name:
                log(f"cached: {spec.name} {target}")
                return StageResult(target, key, True, existing)
            what = "an artifact of other settings or inputs" if existing else "not an artifact of this stage"
            raise UserError(f"{target}: already exists and is {what} (use --force to replace it)")

        work = partial_dir(target, key)
        for stale in target.parent.glob(f".{target.name}.partial-*"):
            if stale != work or not resume:
                shutil.rmtree(stale, ignore_errors=True)
        if resume and work.exists():
            log(f"resuming: {spec.name} from {work}")
        started = time.time()
        try:
            summary = build(work)
            if not work.is_dir():
                raise RuntimeError(f"stage {spec.name!r} did not create its output directory")
        except BaseException:
            if not resumable:
                shutil.rmtree(work, ignore_errors=True)
            raise
        finished = time.time()
        manifest = {
            "stage": spec.name,
            "key": key,
            "settings": dict(spec.settings),
            "inputs": {k: {"path": str(Path(p).absolute()), "hash": h}
                       for (k, p), h in zip(sorted(spec.inputs.items()), spec.input_hashes().values())},
            "versions": _versions(),
            "timings": {"seconds": round(finished - started, 3)},
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "summary": dict(summary or {}),
        }
        write_json(work / MANIFEST, manifest)
        if target.exists():
            trash = target.parent / f".{target.name}.old-{key[:16]}"
            shutil.rmtree(trash, ignore_errors=True)
            os.rename(target, trash)
            os.rename(work, target)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(work, target)
        log(f"built: {spec.name} {target} in {finished - started:.1f} s")
        return StageResult(target, key, False, manifest)
