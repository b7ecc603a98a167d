"""BVH and GLB export: write -> parse back -> the same joints (and vertices) as forward kinematics."""
import json
import struct

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from oohmg_lite import export
from oohmg_lite.body import load_body
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix
from oohmg_lite.skeleton import JOINT_NAMES, PARENTS, REST_OFFSETS, forward_kinematics


@pytest.fixture(scope="module")
def motion():
    g = torch.Generator().manual_seed(0)
    T = 12
    pose = 0.7 * torch.randn(T, 24, 3, generator=g)
    trans = torch.cumsum(0.05 * torch.randn(T, 3, generator=g), 0) + torch.tensor([0.0, 0.95, 0.0])
    return pose, trans


def test_euler_zxy_matches_scipy_and_round_trips():
    g = torch.Generator().manual_seed(1)
    R = axis_angle_to_matrix(2.0 * torch.randn(200, 3, generator=g, dtype=torch.float64))
    e = export.matrix_to_euler_zxy(R)
    ref = Rotation.from_matrix(R.numpy()).as_euler("ZXY")  # upper case = intrinsic: R = Rz Rx Ry
    assert np.abs(e.numpy() - ref).max() < 1e-9
    assert (export.euler_to_matrix(e, "ZXY") - R).abs().max() < 1e-12
    # gimbal lock (x = +-90 deg): the angles differ from the input but the rotation is the same
    locked = export.euler_to_matrix(torch.tensor([[0.3, np.pi / 2, 0.4], [-1.0, -np.pi / 2, 2.0]],
                                                 dtype=torch.float64), "ZXY")
    back = export.euler_to_matrix(export.matrix_to_euler_zxy(locked), "ZXY")
    assert (back - locked).abs().max() < 1e-7


def test_bvh_round_trip_joints(tmp_path, motion):
    pose, trans = motion
    p = export.write_bvh(tmp_path / "m.bvh", pose, trans, fps=30)
    names, parents, offsets, fps, pose2, trans2 = export.read_bvh(p)
    assert names == JOINT_NAMES and parents == PARENTS and fps == 30.0
    assert (offsets - REST_OFFSETS).abs().max() < 1e-6
    assert pose2.shape == pose.shape and trans2.shape == trans.shape
    err = (forward_kinematics(pose2, trans2, offsets) - forward_kinematics(pose, trans)).abs().max()
    assert err < 1e-4
    # the rotations themselves round-trip too (axis-angle may differ by 2 pi, the matrices may not)
    assert (axis_angle_to_matrix(pose2) - axis_angle_to_matrix(pose)).abs().max() < 1e-4


def test_bvh_file_layout(tmp_path, motion):
    pose, trans = motion
    text = export.write_bvh(tmp_path / "m.bvh", pose, trans, fps=20).read_text()
    lines = [ln.strip() for ln in text.splitlines()]
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT pelvis"
    assert sum(ln.startswith("JOINT ") for ln in lines) == 23
    assert sum(ln == "End Site" for ln in lines) == 5  # head, two feet, two hands
    assert lines[4] == "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    assert sum(ln == "CHANNELS 3 Zrotation Xrotation Yrotation" for ln in lines) == 23
    i = lines.index("MOTION")
    assert lines[i + 1] == f"Frames: {len(pose)}" and lines[i + 2] == "Frame Time: 0.05"
    assert len(lines) == i + 3 + len(pose) and all(len(ln.split()) == 6 + 23 * 3 for ln in lines[i + 3:])
    # the first root numbers are trans, in metres
    assert np.allclose([float(x) for x in lines[i + 3].split()[:3]], trans[0].numpy(), atol=1e-6)
    # and centimetres on request: the left knee's 0.385 m drop becomes 38.5
    cm = export.write_bvh(tmp_path / "cm.bvh", pose, trans, fps=20, unit="cm")
    assert "OFFSET 4.000000 -38.500000 0.500000" in cm.read_text()
    _, _, off_cm, _, p_cm, t_cm = export.read_bvh(cm, unit="cm")
    assert (forward_kinematics(p_cm, t_cm, off_cm) - forward_kinematics(pose, trans)).abs().max() < 1e-4


def test_read_bvh_other_channel_order(tmp_path):
    # A hand-written two-joint file in XYZ order (R = Rx Ry Rz), joint names not the kit's.
    text = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
  JOINT knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.0333333
10 90 0 30 0 0 0 0 45
"""
    (tmp_path / "x.bvh").write_text(text)
    names, parents, offsets, fps, pose, trans = export.read_bvh(tmp_path / "x.bvh", unit="cm")
    assert names == ["hips", "knee"] and parents == [-1, 0] and fps == 30.0
    assert torch.allclose(trans[0], torch.tensor([0.1, 0.9, 0.0]))
    assert torch.allclose(offsets[1], torch.tensor([0.0, -0.4, 0.0]))
    R = axis_angle_to_matrix(pose[0].double())
    want = Rotation.from_euler("XYZ", [[30, 0, 0], [0, 0, 45]], degrees=True).as_matrix()
    assert np.abs(R.numpy() - want).max() < 1e-6


def test_bvh_errors(tmp_path, motion):
    pose, trans = motion
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(OohmgError, match="cannot write"):
        export.write_bvh(blocker / "m.bvh", pose, trans)
    # the target is a directory: the rename fails, and no temporary file is left behind
    (tmp_path / "adir").mkdir()
    with pytest.raises(OohmgError, match="cannot write"):
        export.write_bvh(tmp_path / "adir", pose, trans)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "adir"]
    assert list((tmp_path / "adir").iterdir()) == []
    with pytest.raises(OohmgError, match=r"\(T, 24, 3\)"):
        export.write_bvh(tmp_path / "m.bvh", pose[:, :21], trans)
    with pytest.raises(OohmgError, match="fps"):
        export.write_bvh(tmp_path / "m.bvh", pose, trans, fps=0)
    with pytest.raises(OohmgError, match="trans"):
        export.write_bvh(tmp_path / "m.bvh", pose, trans[:3])
    with pytest.raises(OohmgError, match="NaN"):
        export.write_bvh(tmp_path / "m.bvh", pose * float("nan"), trans)
    with pytest.raises(OohmgError, match="names"):
        export.write_bvh(tmp_path / "m.bvh", pose, trans, names=["a b"] * 24)
    good = export.write_bvh(tmp_path / "m.bvh", pose, trans).read_text()
    (tmp_path / "cut.bvh").write_text(good[: len(good) - 300])
    with pytest.raises(OohmgError, match="not a valid BVH"):
        export.read_bvh(tmp_path / "cut.bvh")
    (tmp_path / "junk.bvh").write_text("hello")
    with pytest.raises(OohmgError, match="HIERARCHY"):
        export.read_bvh(tmp_path / "junk.bvh")


# ------------------------------------------------------------------------------------------------ GLB
def _chunks(data: bytes):
    magic, version, length = struct.unpack_from("<III", data, 0)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    return magic, version, length, jlen, jtype, blen, btype


def test_glb_structure(tmp_path, motion):
    pose, trans = motion
    body = load_body()
    p = export.write_glb(tmp_path / "m.glb", pose, trans, fps=25)
    data = p.read_bytes()
    magic, version, length, jlen, jtype, blen, btype = _chunks(data)
    assert data[:4] == b"glTF" and version == 2 and length == len(data)
    assert jtype == 0x4E4F534A and btype == 0x004E4942 and jlen % 4 == 0 and blen % 4 == 0
    assert 12 + 8 + jlen + 8 + blen == len(data)
    gltf = json.loads(data[20:20 + jlen])
    assert gltf["buffers"][0]["byteLength"] == blen
    gltf2, blob = export.read_glb(p)
    assert gltf2 == gltf and len(blob) == blen
    prim = gltf["meshes"][0]["primitives"][0]
    pos_acc = gltf["accessors"][prim["attributes"]["POSITION"]]
    V = body.rest_vertices.shape[0]
    assert pos_acc["count"] == V and gltf["accessors"][prim["indices"]]["count"] == body.faces.size
    pos = export.accessor_array(gltf, blob, prim["attributes"]["POSITION"])
    assert np.allclose(pos_acc["min"], pos.min(0)) and np.allclose(pos_acc["max"], pos.max(0))
    assert np.abs(pos - body.rest_vertices).max() < 1e-6
    w = export.accessor_array(gltf, blob, prim["attributes"]["WEIGHTS_0"])
    assert np.allclose(w.sum(1), 1.0)
    assert [n["name"] for n in gltf["nodes"][:24]] == JOINT_NAMES
    for j in range(1, 24):  # the node tree is the SMPL tree
        assert j in gltf["nodes"][PARENTS[j]]["children"]
    anim = gltf["animations"][0]
    assert len(anim["channels"]) == 25 and {s["interpolation"] for s in anim["samplers"]} == {"LINEAR"}
    times = gltf["accessors"][anim["samplers"][0]["input"]]
    assert times["count"] == len(pose) and times["min"] == [0.0]
    assert abs(times["max"][0] - (len(pose) - 1) / 25) < 1e-6
    assert gltf["asset"]["extras"]["fps"] == 25


def test_glb_round_trip_joints_and_vertices(tmp_path, motion):
    pose, trans = motion
    p = export.write_glb(tmp_path / "m.glb", pose, trans, fps=30)
    frames = [0, 5, len(pose) - 1]
    J = export.glb_joint_positions(p, frames)
    assert (J - forward_kinematics(pose[frames], trans[frames])).abs().max() < 1e-4
    body = load_body()
    v = export.glb_skinned_vertices(p, 5)
    assert (v - body.forward(pose[5], trans[5]).vertices).abs().max() < 1e-4
    # half-way between two frames the pelvis is half-way (LINEAR translation sampler)
    gltf, blob = export.read_glb(p)
    mid = export.glb_world_transforms(gltf, blob, 5.5 / 30)[0, :3, 3]
    assert np.abs(mid - 0.5 * (trans[5] + trans[6]).numpy()).max() < 1e-5
    # an independent reader (trimesh) sees the same mesh
    scene = trimesh.load(p, process=False)
    (mesh,) = scene.geometry.values()
    assert mesh.vertices.shape == body.rest_vertices.shape and len(mesh.faces) == len(body.faces)


def test_glb_frames_mode(tmp_path, motion):
    pose, trans = motion
    body = load_body()
    p = export.write_glb(tmp_path / "f.glb", pose[:4], trans[:4], fps=10, mode="frames")
    assert export.read_glb(p)[0]["asset"]["version"] == "2.0"
    scene = trimesh.load(p, process=False)
    assert len(scene.geometry) == 4
    for t in (0, 3):
        name = f"frame_{t:04d}"
        T, geom = scene.graph[name]
        v = trimesh.transform_points(scene.geometry[geom].vertices, T)
        assert np.abs(v - body.forward(pose[t], trans[t]).vertices.numpy()).max() < 1e-4


def test_glb_errors(tmp_path, motion):
    pose, trans = motion
    with pytest.raises(OohmgError, match="mode"):
        export.write_glb(tmp_path / "m.glb", pose, trans, mode="video")
    blocker = tmp_path / "f"
    blocker.write_text("")
    with pytest.raises(OohmgError, match="cannot write"):
        export.write_glb(blocker / "m.glb", pose, trans)
    good = export.write_glb(tmp_path / "m.glb", pose[:2], trans[:2]).read_bytes()
    (tmp_path / "cut.glb").write_bytes(good[:-100])
    with pytest.raises(OohmgError, match="header says"):
        export.read_glb(tmp_path / "cut.glb")
    (tmp_path / "bad.glb").write_bytes(b"GLTF" + good[4:])
    with pytest.raises(OohmgError, match="magic"):
        export.read_glb(tmp_path / "bad.glb")
