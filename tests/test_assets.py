import json
import os
import subprocess
import sys

import pytest
import torch

from oohmg_lite import assets
from oohmg_lite.errors import OohmgError


@pytest.fixture()
def tmp_assets(tmp_path, monkeypatch):
    monkeypatch.setenv("OOHMG_ASSETS", str(tmp_path))
    return tmp_path


def test_register_and_load_checks_hash(tmp_assets):
    assets.atomic_save({"w": torch.arange(4.0)}, tmp_assets / "m.pt")
    entry = assets.register_asset("m.pt", made_by="test", licence="MIT")
    assert len(entry["sha256"]) == 64
    assert torch.equal(assets.load_checkpoint("m.pt")["w"], torch.arange(4.0))
    raw = bytearray((tmp_assets / "m.pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_assets / "m.pt").write_bytes(bytes(raw))
    with pytest.raises(OohmgError, match="sha256"):
        assets.load_checkpoint("m.pt")


def test_unsafe_pickle_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))
    torch.save({"x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(OohmgError, match="cannot be loaded safely"):
        assets.load_checkpoint(tmp_path / "evil.pt")


def test_missing_and_unknown(tmp_assets):
    with pytest.raises(OohmgError, match="not in the manifest"):
        assets.asset_path("nothing.pt")
    with pytest.raises(OohmgError, match="does not exist"):
        assets.load_checkpoint(tmp_assets / "absent.pt")


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.bin"

    def boom(tmp):
        open(tmp, "wb").write(b"half")
        raise OSError(28, "No space left on device")
    with pytest.raises(OohmgError, match="cannot write"):
        assets.atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_unwritable_dir():
    with pytest.raises(OohmgError, match="cannot write"):
        assets.atomic_save({}, "/proc/definitely/not/here.pt")


def test_shipped_manifest_matches_files():
    man = assets.read_manifest()
    for name, entry in man["files"].items():
        assert assets.sha256_file(assets.assets_dir() / name) == entry["sha256"], name
        assert entry.get("licence") and entry.get("made_by"), name


def test_manifest_is_json():
    json.loads((assets.REPO_ROOT / "assets" / "manifest.json").read_text())


def test_atomic_write_keeps_the_mode_of_a_replaced_file(tmp_path):
    target = tmp_path / "private.bin"
    target.write_bytes(b"old")
    target.chmod(0o600)
    assets.atomic_write(target, lambda tmp: open(tmp, "wb").write(b"new"))
    assert target.read_bytes() == b"new" and target.stat().st_mode & 0o777 == 0o600
    fresh = assets.atomic_write(tmp_path / "fresh.bin", lambda tmp: open(tmp, "wb").write(b"x"))
    umask = os.umask(0)
    os.umask(umask)
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~umask


def test_atomic_write_onto_a_directory_refused(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(OohmgError, match="is a directory"):
        assets.atomic_write(tmp_path / "d", lambda tmp: open(tmp, "wb").write(b"x"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_load_checkpoint_empty_and_truncated_files(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(OohmgError, match=r"empty \(0 bytes\)"):
        assets.load_checkpoint(empty)
    whole = tmp_path / "whole.pt"
    torch.save({"w": torch.arange(1000.0)}, whole)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(whole.read_bytes()[:len(whole.read_bytes()) // 2])
    with pytest.raises(OohmgError, match=r"cannot be loaded safely: \S"):
        assets.load_checkpoint(cut)


def test_staged_files_are_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    with pytest.raises(RuntimeError):
        with assets.StagedFiles() as out:
            out.stage(a).write_text("new a")
            out.stage(b).write_text("new b")
            raise RuntimeError("the second output failed")
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]        # no temporaries left
    with assets.StagedFiles() as out:
        out.stage(a).write_text("new a")
        out.stage(b).write_text("new b")
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_remove_stale_temporaries(tmp_path):
    target = tmp_path / "w.pt"
    stale = [tmp_path / ".w.pt.abc123.tmp", tmp_path / ".w.pt.x_9Z.tmp"]
    keep = [tmp_path / ".w.pt.ckpt.abc123.tmp", tmp_path / "w.pt", tmp_path / ".other.pt.abc.tmp"]
    for p in stale + keep:
        p.write_bytes(b"")
    assert sorted(assets.remove_stale_temporaries(target)) == sorted(stale)
    assert sorted(tmp_path.iterdir()) == sorted(keep)


REGISTER_MANY = """
import sys
from pathlib import Path
from oohmg_lite import assets
tag = sys.argv[1]
for i in range(100):
    name = f"{tag}/{i}.bin"
    (assets.assets_dir() / tag).mkdir(exist_ok=True)
    (assets.assets_dir() / name).write_bytes(f"{tag} {i}".encode())
    assets.register_asset(name, made_by="test", licence="MIT")
"""


def test_register_asset_from_two_processes_loses_nothing(tmp_assets):
    env = {**os.environ, "OOHMG_ASSETS": str(tmp_assets)}
    procs = [subprocess.Popen([sys.executable, "-c", REGISTER_MANY, tag], env=env) for tag in ("a", "b")]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    files = assets.read_manifest()["files"]
    assert len(files) == 200 and {f"{t}/{i}.bin" for t in "ab" for i in range(100)} == set(files)
    assert files["b/7.bin"]["sha256"] == assets.sha256_file(tmp_assets / "b" / "7.bin")
