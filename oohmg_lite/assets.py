"""Shipped weights and data: one manifest, one loader that checks the hash, atomic writes.

``assets/manifest.json`` lists every shipped file with its sha256, how it was made (the command),
its configuration, training data and licence. ``load_checkpoint`` refuses a file whose hash differs from
the manifest, and loads with ``torch.load(weights_only=True)`` so a tampered file cannot run code.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from .errors import OohmgError

REPO_ROOT = Path(__file__).resolve().parent.parent


def assets_dir() -> Path:
    """``$OOHMG_ASSETS`` if set, else the repository's ``assets/``."""
    return Path(os.environ.get("OOHMG_ASSETS", REPO_ROOT / "assets"))


def manifest_path() -> Path:
    return assets_dir() / "manifest.json"


def read_manifest() -> dict:
    p = manifest_path()
    if not p.exists():
        return {"files": {}}
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise OohmgError(f"assets manifest {p} is not valid JSON: {e}") from None


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _temporary_prefix(path: Path) -> str:
    return "." + path.name + "."


def temporary_beside(path: str | os.PathLike) -> Path:
    """A new empty file ``.NAME.XXXX.tmp`` in ``path``'s folder (same filesystem, so renaming onto ``path``
    is atomic), with the mode ``path`` has or would get. Raises ``OohmgError`` if the folder refuses it."""
    path = Path(path)
    if path.is_dir():
        raise OohmgError(f"cannot write {path}: it is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_temporary_prefix(path), suffix=".tmp")
    except OSError as e:
        raise OohmgError(f"cannot write {path}: {e.strerror}") from None
    try:
        # mkstemp makes 0600 files: keep the mode of the file being replaced, else the usual one
        os.fchmod(fd, os.stat(path).st_mode & 0o7777 if path.exists() else 0o666 & ~_umask())
    finally:
        os.close(fd)
    return Path(tmp)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete the ``.NAME.XXXX.tmp`` files a killed writer of ``path`` left behind; return them."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    stale = [p for p in path.parent.glob(_temporary_prefix(path) + "*.tmp")
             if p.name[len(_temporary_prefix(path)):-4].replace("_", "").isalnum()]  # mkstemp's XXXX, no dots
    for p in stale:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    return stale


def atomic_write(path: str | os.PathLike, write_fn) -> Path:
    """Call ``write_fn(tmp_path)`` then rename onto ``path``: readers never see half a file, a failure
    leaves the old file as it was, and a replaced file keeps its permissions."""
    path = Path(path)
    tmp = temporary_beside(path)
    try:
        write_fn(str(tmp))
        os.replace(tmp, path)
    except OSError as e:
        raise OohmgError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


class StagedFiles:
    """Several output files, all or nothing: ``stage(path)`` gives a temporary to write ``path``'s content
    to; leaving the ``with`` block normally renames every temporary onto its path, an exception deletes
    them all and leaves every old file as it was.

    >>> with StagedFiles() as out:                       # doctest: +SKIP
    ...     write_bvh(out.stage("m.bvh"), ...); write_glb(out.stage("m.glb"), ...)
    """

    def __init__(self):
        self._staged: list[tuple[Path, Path]] = []

    def stage(self, path: str | os.PathLike) -> Path:
        tmp = temporary_beside(path)
        self._staged.append((tmp, Path(path)))
        return tmp

    def __enter__(self) -> "StagedFiles":
        return self

    def __exit__(self, kind, value, tb) -> None:
        try:
            if kind is None:
                for tmp, path in self._staged:
                    try:
                        os.replace(tmp, path)
                    except OSError as e:
                        raise OohmgError(f"cannot write {path}: {e.strerror or e}") from None
        finally:
            for tmp, _ in self._staged:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()


def atomic_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` through a temporary file."""
    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


def asset_path(name: str, verify: bool = True) -> Path:
    """Path of a shipped asset (``name`` relative to ``assets/``), its sha256 checked against the manifest."""
    entry = read_manifest()["files"].get(name)
    p = assets_dir() / name
    if entry is None:
        raise OohmgError(f"asset {name!r} is not in the manifest {manifest_path()}")
    if not p.exists():
        raise OohmgError(f"asset {name!r} is missing: expected {p}")
    if verify:
        got = sha256_file(p)
        if got != entry["sha256"]:
            raise OohmgError(f"asset {name!r} failed its sha256 check (manifest {entry['sha256'][:12]}..., "
                             f"file {got[:12]}...): the file is corrupt or was changed; restore it with git")
    return p


def load_checkpoint(path_or_name: str | os.PathLike, expected_sha256: str | None = None) -> dict:
    """Load a checkpoint safely.

    A name listed in the manifest is hash-checked against it; any other path is checked against
    ``expected_sha256`` when given. Always ``weights_only=True``.
    """
    name = str(path_or_name)
    if name in read_manifest()["files"]:
        p = asset_path(name)
    else:
        p = Path(path_or_name)
        if not p.exists():
            raise OohmgError(f"checkpoint {p} does not exist")
        if expected_sha256 is not None and sha256_file(p) != expected_sha256:
            raise OohmgError(f"checkpoint {p} failed its sha256 check")
    if p.is_file() and p.stat().st_size == 0:
        raise OohmgError(f"checkpoint {p} is empty (0 bytes): a write was cut short; delete it")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for corrupt or unsafe pickles
        why = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
        raise OohmgError(f"checkpoint {p} cannot be loaded safely: {why}") from None


@contextlib.contextmanager
def _manifest_lock():
    """An exclusive ``flock`` on the assets folder itself: one read-modify-write of the manifest at a time,
    across processes. (Not on manifest.json, which each rewrite replaces; and the folder, unlike a lock
    file, leaves nothing behind for git to list.)"""
    folder = assets_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder, os.O_RDONLY)
    except OSError as e:
        raise OohmgError(f"cannot lock the assets manifest (folder {folder}): {e.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def register_asset(name: str, made_by: str, licence: str, **info: Any) -> dict:
    """Record ``assets/name`` in the manifest with its current sha256 (call after writing the file).

    Safe with several processes registering at once: the read-modify-write holds the manifest lock and the
    rewrite is atomic, so no entry is lost.
    """
    p = assets_dir() / name
    entry = {"sha256": sha256_file(p), "bytes": p.stat().st_size, "made_by": made_by, "licence": licence, **info}
    with _manifest_lock():
        man = read_manifest()
        man["files"][name] = entry
        man["files"] = dict(sorted(man["files"].items()))
        atomic_write(manifest_path(), lambda tmp: Path(tmp).write_text(json.dumps(man, indent=2) + "\n"))
    return entry
