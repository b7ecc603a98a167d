import json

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
