"""The on-disk stage cache (docs/design.md §5 "Cache").

A stage is a function of its resolved settings and its inputs. Its key is the sha256 of the stage
name, the settings, the inputs' keys (an upstream artifact's manifest key) or content hashes (a user
file or folder), the package version and :func:`code_fingerprint`. An artifact is a directory holding
``manifest.json``.

Crash safety: the artifact is built in a hidden sibling ``.<name>.partial-<key16>`` and renamed into
place only when complete, so a crash or Ctrl-C never leaves a half artifact at the target; a
replaced artifact is swapped out atomically and removed (:func:`gcl.files.replace_directory`; a
kill -9 at any moment leaves the old artifact or the new one). Those are the staging
names of :mod:`gcl.files`: whatever a killed run left is swept by the next run on the same target.
The manifest records every file's size, modification time and sha256: a cache hit checks sizes
and times (hashing a file whose time moved) and rebuilds an artifact that no longer matches, and an
input artifact edited in place is identified by its content, not its key. A resumable stage (train) keeps its partial directory on failure so ``--resume`` can continue it
(even under a new key, when only a setting that the stage's resume check ignores changed); any
other stage removes it. Concurrency: an ``fcntl`` lock per target serialises builders, so two runs
at once build once and the second finds the first's artifact; leftovers are swept only under it.

``--force`` replaces only an artifact of the same stage or an empty folder, and an output that
overlaps an input (equal, inside it, or holding it) is refused before any work.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gcl
from gcl.errors import UserError, check_terminated
from gcl.files import (jsonable, log, read_json, recover_aside, remove_path, replace_directory, staging_leftovers,
                       staging_owner, staging_path, sweep_leftovers, target_lock, write_json)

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
    directories and lock files of the cache are skipped. An artifact whose files no longer match
    its manifest is hashed by content, so whatever was built from it is rebuilt.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file or directory")
    manifest = read_manifest(path) if path.is_dir() else None
    if manifest and isinstance(manifest.get("key"), str) and artifact_changed(path, manifest) is None:
        return "artifact:" + manifest["key"]  # an artifact edited in place is hashed by content below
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


def artifact_files(root: Path) -> dict[str, dict[str, Any]]:
    """Every file of an artifact (but its manifest): relative path → size, mtime and sha256."""
    out: dict[str, dict[str, Any]] = {}
    for file in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        rel = file.relative_to(root).as_posix()
        if rel == MANIFEST:
            continue
        digest = hashlib.sha256()
        _hash_file(file, digest)
        st = file.stat()
        out[rel] = {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": digest.hexdigest()}
    return out


def artifact_changed(root: Path, manifest: Mapping[str, Any]) -> str | None:
    """Why the artifact's files differ from what its manifest recorded, or None when they match.

    Sizes and modification times first; a file whose time moved is hashed, so a touch alone is no
    change. A manifest without file records (an older version's) is taken as it is."""
    recorded = manifest.get("files")
    if not isinstance(recorded, Mapping):
        return None
    root = Path(root)
    present = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()} - {MANIFEST}
    for rel in sorted(present - set(recorded)):
        return f"{rel}: not in the manifest"
    for rel, want in sorted(recorded.items()):
        path = root / rel
        if not path.is_file():
            return f"{rel}: missing"
        st = path.stat()
        if st.st_size != want.get("size"):
            return f"{rel}: size {st.st_size}, the manifest says {want.get('size')}"
        if st.st_mtime_ns != want.get("mtime_ns"):
            digest = hashlib.sha256()
            _hash_file(path, digest)
            if digest.hexdigest() != want.get("sha256"):
                return f"{rel}: content differs from the manifest's hash"
    return None


# The TOML files under gcl/configs are data that reach a stage only through its resolved settings (a
# task's learner defaults are merged into train's before its key is taken; a run config becomes the
# stages' settings), so they stay out of the fingerprint: editing one task's file re-keys only the
# stages that read it.
SETTINGS_DATA = ("configs",)


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the package's own source files (and model XML): a code change within one version is a
    new key too. The settings data under :data:`SETTINGS_DATA` is keyed through the settings instead."""
    root = Path(gcl.__file__).parent
    digest = hashlib.sha256()
    for file in sorted(root.rglob("*")):
        rel = file.relative_to(root)
        if (file.is_file() and file.suffix in (".py", ".xml", ".toml") and "__pycache__" not in file.parts
                and rel.parts[0] not in SETTINGS_DATA):
            digest.update(rel.as_posix().encode() + b"\0")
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
    return staging_path(target, "partial", key[:16])


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def check_disjoint(spec: StageSpec, target: Path) -> None:
    """Refuse an output equal to an input, inside one, or holding one (symlinks resolved)."""
    out = os.path.realpath(target)
    for name, path in sorted(spec.inputs.items()):
        inp = os.path.realpath(path)
        if _inside(out, inp) or _inside(inp, out):
            where = "is" if out == inp else "is inside" if _inside(out, inp) else "holds"
            raise UserError(f"{target}: {spec.name}: the output {where} the input {name} {path}; "
                            "choose an output folder apart from the inputs")


def _check_replaceable(target: Path, existing: dict[str, Any] | None, stage: str, lead: str = "") -> None:
    """--force may replace an artifact of the same stage or an empty folder, nothing else."""
    if target.is_dir() and not target.is_symlink():
        if existing is not None and existing.get("stage") == stage:
            return
        if not any(target.iterdir()):
            return
        what = (f"an artifact of the {existing.get('stage')!r} stage" if existing and existing.get("stage")
                else "not an artifact (no manifest.json of a stage)")
    else:
        what = "not a folder"
    if lead:
        raise UserError(f"{target}: {lead} is {what}; --force replaces only an artifact of the {stage} stage "
                        "or an empty folder: choose another output")
    raise UserError(f"{target}: --force replaces only an artifact of the {stage} stage or an empty folder; "
                    f"this is {what}, so nothing was changed")


ResumeCheck = Callable[[Path], "bool | str"]


def _adopt_partial(target: Path, work: Path, check: ResumeCheck, siblings: bool,
                   log: Callable[[str], None]) -> None:
    """Continue the newest earlier partial build that ``check`` accepts, by renaming it to ``work``.

    Candidates are the partial folders of ``target`` and, with ``siblings``, of every target in the
    same folder (``run``'s ``cache/<stage>/<key16>``), skipping those a live run holds. ``check``
    says True (resumable with these settings), False (nothing to resume) or why not; when none is
    accepted but one was refused, that is a UserError naming the reason.
    """
    if work.exists():
        verdict = check(work)
        if verdict is True or verdict is False:
            return  # the same key: the stage body decides (resume, or start afresh)
        raise UserError(f"{work}: cannot resume: {verdict}")
    if siblings:
        names = sorted({o[0] for p in target.parent.iterdir()
                        if (o := staging_owner(p)) is not None and o[1] == "partial"})
    else:
        names = [target.name]
    refused: list[tuple[float, Path, str]] = []
    accepted: list[tuple[float, Path, str]] = []
    for name in names:
        for cand in staging_leftovers(target.parent / name, ("partial",)):
            if not cand.is_dir() or (cand / MANIFEST).is_file():
                continue  # a finished artifact (see _sweep_finished), not a build
            verdict = check(cand)
            if verdict is True:
                accepted.append((cand.stat().st_mtime, cand, name))
            elif verdict is not False:
                refused.append((cand.stat().st_mtime, cand, str(verdict)))
    for _, cand, name in sorted(accepted, reverse=True):
        if name == target.name:
            os.rename(cand, work)
        else:
            with target_lock(target.parent / name, blocking=False) as held:
                if not held or not cand.is_dir():
                    continue  # a live run is building that target: not an orphan
                os.rename(cand, work)
        log(f"resuming from {cand.name} (renamed {work.name})")
        return
    if refused:
        _, cand, why = max(refused)
        raise UserError(f"{cand}: cannot resume: {why} (run without --resume to start afresh)")


def _cached(spec: StageSpec, target: Path, key: str, force: bool, resumable: bool,
            log: Callable[[str], None]) -> StageResult | None:
    """Under ``target``'s lock: the artifact there if it is this stage's, of this key and intact (a cache
    hit), else None when a build may replace what is there; a UserError when nothing may be replaced."""
    existing = read_manifest(target) if target.is_dir() else None
    ours = existing is not None and existing.get("key") == key and existing.get("stage") == spec.name
    changed = artifact_changed(target, existing) if ours else None
    if ours and changed is not None:  # edited, truncated or replaced since it was built
        log(f"changed: {spec.name} {target}: {changed}; rebuilding it")
    if target.exists() and not force and not (ours and changed is not None):
        if ours:
            sweep_leftovers(target, kinds=("old",) if resumable else ("partial", "old"))
            log(f"cached: {spec.name} {target}")
            return StageResult(target, key, True, existing)
        _check_replaceable(target, existing, spec.name, "already exists and")
        what = "an artifact of other settings or inputs" if existing else "an empty folder"
        raise UserError(f"{target}: already exists and is {what} (use --force to replace it)")
    if target.exists() or target.is_symlink():
        _check_replaceable(target, existing, spec.name)
    return None


def _work_dir(spec: StageSpec, target: Path, key: str, resume: bool, resumable: bool,
              resume_check: ResumeCheck | None, resume_siblings: bool, log: Callable[[str], None]) -> Path:
    """The partial directory the build fills: an earlier one adopted when resuming, and the leftovers of
    dead runs swept (a resumable stage keeps its partial folders when it resumes)."""
    work = partial_dir(target, key)
    if resume and resumable:
        sweep_leftovers(target, kinds=("old",))
        if resume_check is not None:
            _adopt_partial(target, work, resume_check, resume_siblings, log)
        if work.exists():
            log(f"resuming: {spec.name} from {work}")
    else:
        sweep_leftovers(target)
    return work


def _build(spec: StageSpec, work: Path, build: Callable[[Path], Mapping[str, Any] | None],
           resumable: bool) -> Mapping[str, Any] | None:
    """``build(work)``'s summary; on any failure the partial directory goes unless the stage is resumable."""
    try:
        summary = build(work)
        if not work.is_dir():
            raise RuntimeError(f"stage {spec.name!r} did not create its output directory")
        check_terminated()
    except BaseException:
        if not resumable:
            shutil.rmtree(work, ignore_errors=True)
        raise
    return summary


def _manifest(spec: StageSpec, key: str, work: Path, summary: Mapping[str, Any] | None, seconds: float) -> dict:
    """The manifest of the artifact built in ``work``: what produced it and the files a cache hit checks."""
    return {
        "stage": spec.name,
        "key": key,
        "settings": dict(spec.settings),
        "inputs": {k: {"path": str(Path(p).absolute()), "hash": h}
                   for (k, p), h in zip(sorted(spec.inputs.items()), spec.input_hashes().values())},
        "versions": _versions(),
        "timings": {"seconds": round(seconds, 3)},
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "summary": dict(summary or {}),
        "files": artifact_files(work),  # what a cache hit checks the artifact against
    }


def _install(work: Path, target: Path, key: str) -> None:
    """Rename the complete ``work`` to ``target``; a replaced artifact is swapped out atomically
    (:func:`gcl.files.replace_directory`), then removed."""
    if target.exists() or target.is_symlink():
        replace_directory(work, target, staging_path(target, "old", key[:16]))
    else:
        os.rename(work, target)


def _sweep_finished(target: Path) -> None:
    """Remove ``target``'s partial folders that hold a manifest: finished artifacts (an old one a kill
    left after the swap, a new one a kill kept from its rename), never a build to resume."""
    for cand in staging_leftovers(target, ("partial",)):
        if (cand / MANIFEST).is_file():
            remove_path(cand)


def run_stage(
    spec: StageSpec,
    target: Path,
    build: Callable[[Path], Mapping[str, Any] | None],
    *,
    force: bool = False,
    resume: bool = False,
    resumable: bool = False,
    resume_check: ResumeCheck | None = None,
    resume_siblings: bool = False,
    log: Callable[[str], None] = log,
) -> StageResult:
    """Build ``spec`` into ``target`` unless an artifact with the same key is already there.

    ``build(work_dir)`` must create ``work_dir`` (it does not exist unless resuming) and fill it;
    it returns a summary stored in the manifest. ``target`` existing with another key (or none) is
    refused unless ``force``; ``force`` replaces only an artifact of this stage or an empty folder,
    and only once the new one is complete. An output overlapping an input is refused first.
    ``resumable`` stages keep their partial directory on failure; ``resume`` continues from it
    instead of starting afresh: the one of this key, else the newest earlier one (of this target,
    or with ``resume_siblings`` of any target in its folder) that ``resume_check`` accepts.
    Leftovers of dead runs on ``target`` are swept under its lock (a resumable stage's partial
    folders only when it starts afresh).
    """
    target = Path(target).absolute()
    check_disjoint(spec, target)
    key = spec.key()
    target.parent.mkdir(parents=True, exist_ok=True)
    with target_lock(target):
        recover_aside(target, MANIFEST)
        _sweep_finished(target)
        hit = _cached(spec, target, key, force, resumable, log)
        if hit is not None:
            return hit
        work = _work_dir(spec, target, key, resume, resumable, resume_check, resume_siblings, log)
        started = time.time()
        summary = _build(spec, work, build, resumable)
        finished = time.time()
        manifest = _manifest(spec, key, work, summary, finished - started)
        write_json(work / MANIFEST, manifest)
        _install(work, target, key)
        log(f"built: {spec.name} {target} in {finished - started:.1f} s")
        return StageResult(target, key, False, manifest)
