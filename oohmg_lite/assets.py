"""Shipped weights and data: one manifest, one loader that checks the hash, atomic writes.

``assets/manifest.json`` lists every shipped file with its sha256, how it was made (the command),
its configuration, training data and licence. ``load_checkpoint`` refuses a file whose hash differs from
the manifest, and loads with ``torch.load(weights_only=True)`` so a tampered file cannot run code.
"""
from __future__ import annotations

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


def atomic_write(path: str | os.PathLike, write_fn) -> Path:
    """Call ``write_fn(tmp_path)`` then rename onto ``path``: readers never see half a file."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    except OSError as e:
        raise OohmgError(f"cannot write {path}: {e.strerror}") from None
    os.close(fd)
    try:
        write_fn(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except OSError as e:
        raise OohmgError(f"cannot write {path}: {e.strerror}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for corrupt or unsafe pickles
        raise OohmgError(f"checkpoint {p} cannot be loaded safely: {str(e).splitlines()[0][:200]}") from None


def register_asset(name: str, made_by: str, licence: str, **info: Any) -> dict:
    """Record ``assets/name`` in the manifest with its current sha256 (call after writing the file)."""
    p = assets_dir() / name
    entry = {"sha256": sha256_file(p), "bytes": p.stat().st_size, "made_by": made_by, "licence": licence, **info}
    man = read_manifest()
    man["files"][name] = entry
    man["files"] = dict(sorted(man["files"].items()))
    atomic_write(manifest_path(), lambda tmp: Path(tmp).write_text(json.dumps(man, indent=2) + "\n"))
    return entry
