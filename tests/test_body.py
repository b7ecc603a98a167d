"""The body: the mannequin's mesh and posing, the SMPL path on a synthetic SMPL-format model file."""
import pickle

import numpy as np
import pytest
import torch

from oohmg_lite import body, skeleton
from oohmg_lite.body import Mannequin, SMPLBody, load_body
from oohmg_lite.errors import OohmgError

J = skeleton.JOINT_INDEX


@pytest.fixture(scope="module")
def man():
    return Mannequin()


def _pose(**rot):
    p = torch.zeros(24, 3)
    for name, aa in rot.items():
        p[J[name]] = torch.tensor(aa, dtype=torch.float32)
    return p


def _verts_of(m, *names):
    return np.isin(m.vertex_joint, [J[n] for n in names])


# ---- the mesh -------------------------------------------------------------------------------------

def test_mesh_size_and_closed_parts(man):
    assert 2000 <= len(man.faces) <= 8000
    assert man.faces.dtype == np.int64 and man.faces.shape[1] == 3
    assert man.faces.max() == man.num_vertices - 1
    assert man.vertex_colors.shape == (man.num_vertices, 4) and man.vertex_colors.dtype == np.uint8
    tm = man.mesh(torch.zeros(24, 3))
    assert tm.is_watertight and tm.is_winding_consistent
    parts = tm.split(only_watertight=False)
    assert len(parts) == man.num_parts >= 24
    # Outward normals: every closed part encloses a positive volume.
    assert min(p.volume for p in parts) > 0
    assert all(p.is_watertight for p in parts)
    # Roughly a human's volume (~0.07 m^3 for 70 kg), counting overlaps of parts.
    assert 0.04 < tm.volume < 0.12


def test_human_proportions_and_facing(man):
    v = man.rest_vertices
    height = v[:, 1].max() - v[:, 1].min()
    assert 1.7 < height < 1.9
    span = v[:, 0].max() - v[:, 0].min()  # T-pose arm span ~ height
    assert 0.9 * height < span < 1.1 * height
    # Left/right symmetric about x = 0.
    assert abs(v[:, 0].max() + v[:, 0].min()) < 1e-5
    # The face marker (nose) points to +z: it is the front-most part of the head.
    head = _verts_of(man, "head")
    nose = head & (man.vertex_colors[:, 0] == body.NOSE_RGB[0])
    assert nose.sum() > 10
    assert v[nose, 2].max() == pytest.approx(v[head, 2].max())
    assert v[nose, 2].min() > v[head & ~nose, 2].mean() + 0.05
    # Toes point forward too.
    feet = _verts_of(man, "left_foot", "right_foot")
    assert v[feet, 2].mean() > skeleton.rest_joints()[J["left_ankle"], 2] + 0.1


def test_rest_pose_reproduces_skeleton(man):
    out = man.forward(torch.zeros(24, 3))
    assert torch.allclose(out.joints, skeleton.rest_joints(), atol=1e-6)
    assert np.allclose(out.vertices.numpy(), man.rest_vertices, atol=1e-6)
    t = torch.tensor([0.3, 0.9, -0.2])
    moved = man.forward(torch.zeros(24, 3), t)
    assert torch.allclose(moved.vertices, out.vertices + t, atol=1e-6)
    assert torch.allclose(moved.joints[0], t)


def test_vertices_follow_bones(man):
    rest = man.forward(torch.zeros(24, 3)).vertices
    up = man.forward(_pose(left_shoulder=(0.0, 0.0, 1.3))).vertices  # abduct the left arm upwards
    lhand = _verts_of(man, "left_wrist", "left_hand")
    rside = _verts_of(man, "right_shoulder", "right_elbow", "right_wrist", "right_hand", "right_hip")
    rise = (up[lhand, 1] - rest[lhand, 1]).mean().item()
    assert rise > 0.4
    assert torch.allclose(up[rside], rest[rside])
    # Bending the left knee moves the left foot backwards (-z) and up, nothing above the knee.
    kb = man.forward(_pose(left_knee=(1.5, 0.0, 0.0))).vertices
    lfoot = _verts_of(man, "left_ankle", "left_foot")
    assert (kb[lfoot, 2] - rest[lfoot, 2]).mean() < -0.2
    assert (kb[lfoot, 1] - rest[lfoot, 1]).mean() > 0.2
    assert torch.allclose(kb[_verts_of(man, "left_hip", "pelvis")], rest[_verts_of(man, "left_hip", "pelvis")])
    # Rigid parts: distances inside a part are preserved by any pose.
    pose = torch.randn(24, 3, generator=torch.Generator().manual_seed(0)) * 0.5
    pv = man.forward(pose).vertices
    idx = np.flatnonzero(_verts_of(man, "left_elbow"))
    def dist(x):
        return (x[:, None] - x[None]).norm(dim=-1)
    assert torch.allclose(dist(pv[idx]), dist(rest[idx]), atol=1e-5)


def test_batch_shapes_and_gradient(man):
    g = torch.Generator().manual_seed(1)
    pose = (torch.randn(2, 3, 24, 3, generator=g) * 0.4).requires_grad_(True)
    trans = torch.randn(2, 3, 3, generator=g)
    out = man.forward(pose, trans)
    assert out.vertices.shape == (2, 3, man.num_vertices, 3)
    assert out.joints.shape == (2, 3, 24, 3)
    one = man(pose[1, 2], trans[1, 2])
    assert torch.allclose(one.vertices, out.vertices[1, 2], atol=1e-5)
    out.vertices[..., 1].sum().backward()
    assert torch.isfinite(pose.grad).all()
    assert pose.grad[:, :, J["left_shoulder"]].abs().sum() > 0
    assert pose.grad[:, :, J["pelvis"]].abs().sum() > 0


def test_skeleton_segments(man):
    joints = man.forward(torch.zeros(4, 24, 3)).joints
    seg = man.skeleton_segments(joints)
    assert seg.shape == (4, 23, 2, 3)
    lengths = (seg[..., 1, :] - seg[..., 0, :]).norm(dim=-1)
    assert torch.allclose(lengths[0], skeleton.REST_OFFSETS[1:].norm(dim=-1), atol=1e-6)
    assert torch.equal(seg[0, J["left_elbow"] - 1, 0], joints[0, J["left_shoulder"]])


def test_bad_input(man):
    with pytest.raises(OohmgError, match="NaN"):
        man.forward(torch.full((24, 3), float("nan")))
    with pytest.raises(OohmgError, match="24, 3"):
        man.forward(torch.zeros(21, 3))
    with pytest.raises(OohmgError):
        man.forward(np.zeros((24, 3)))
    with pytest.raises(OohmgError, match="trans"):
        man.forward(torch.zeros(24, 3), torch.zeros(2))
    with pytest.raises(OohmgError):
        man.mesh(torch.zeros(2, 24, 3))


def test_load_body(monkeypatch):
    assert load_body() is load_body("mannequin")
    assert isinstance(load_body(), Mannequin)
    with pytest.raises(OohmgError, match="unknown body"):
        load_body("robot")
    monkeypatch.delenv(body.SMPL_ENV, raising=False)
    with pytest.raises(OohmgError, match="smpl.is.tue.mpg.de") as e:
        load_body("smpl")
    assert body.SMPL_ENV in str(e.value)
    with pytest.raises(OohmgError, match="does not exist"):
        load_body("smpl", model_path="/nonexistent/SMPL_NEUTRAL.pkl")


# ---- SMPL through smplx, on a synthetic model file in SMPL's format --------------------------------

TEMPLATE_SHIFT = np.array([0.0, -0.22, 0.03])  # SMPL's template has its pelvis below the origin


def _synthetic_smpl(man) -> dict:
    """A tiny SMPL-format model: the mannequin's rest mesh as template, rigid skinning weights, a joint
    regressor that reproduces ``skeleton.rest_joints`` exactly, a few random shape directions."""
    rng = np.random.default_rng(0)
    v = man.rest_vertices.astype(np.float64) + TEMPLATE_SHIFT
    joints = skeleton.rest_joints().double().numpy() + TEMPLATE_SHIFT
    nv = len(v)
    reg = np.zeros((24, nv))
    for j in range(24):
        idx = np.flatnonzero(man.vertex_joint == j)
        # Min-norm affine weights over the joint's own part: sum w = 1 and sum w v = joint.
        A = np.vstack([v[idx].T, np.ones(len(idx))])
        reg[j, idx] = np.linalg.lstsq(A, np.append(joints[j], 1.0), rcond=None)[0]
    weights = np.eye(24)[man.vertex_joint]
    parents = np.array(skeleton.PARENTS, dtype=np.int64)
    parents[0] = 4294967295  # as in SMPL's files (uint32 -1); smplx resets it to -1
    return {
        "v_template": v, "shapedirs": rng.normal(0, 0.01, (nv, 3, 10)), "posedirs": np.zeros((nv, 3, 207)),
        "J_regressor": reg, "weights": weights, "kintree_table": np.stack([parents, np.arange(24)]),
        "f": man.faces.astype(np.uint32),
    }


@pytest.fixture(scope="module")
def smpl_file(man, tmp_path_factory):
    path = tmp_path_factory.mktemp("smpl") / "SMPL_NEUTRAL.pkl"
    with open(path, "wb") as f:
        pickle.dump(_synthetic_smpl(man), f)
    return path


def test_smpl_rest_pose_matches_template(man, smpl_file):
    sb = SMPLBody(smpl_file)
    out = sb.forward(torch.zeros(2, 24, 3))
    assert out.vertices.shape == (2, man.num_vertices, 3) and out.joints.shape == (2, 24, 3)
    assert sb.faces.dtype == np.int64 and sb.faces.shape == man.faces.shape
    # Template minus its pelvis: the kit puts the pelvis at the origin.
    assert np.allclose(out.vertices[0].numpy(), man.rest_vertices, atol=1e-5)
    assert torch.allclose(out.joints[1], skeleton.rest_joints(), atol=1e-5)
    assert np.allclose(sb.rest_vertices, man.rest_vertices, atol=1e-5)
    assert np.array_equal(sb.vertex_joint, man.vertex_joint)


def test_smpl_matches_mannequin_when_posed(man, smpl_file):
    """Same skeleton, same rigid weights: smplx's LBS and the kit's FK must agree (rotation conventions)."""
    sb = SMPLBody(smpl_file)
    g = torch.Generator().manual_seed(3)
    pose = torch.randn(3, 24, 3, generator=g) * 0.6
    trans = torch.randn(3, 3, generator=g)
    a, b = sb.forward(pose, trans), man.forward(pose, trans)
    assert torch.allclose(a.joints, b.joints, atol=1e-4)
    assert torch.allclose(a.vertices, b.vertices, atol=1e-4)
    assert torch.allclose(a.joints[:, 0], trans, atol=1e-5)
    # Shape parameters do change the body.
    fat = SMPLBody(smpl_file, betas=torch.full((10,), 2.0)).forward(torch.zeros(24, 3))
    assert (fat.vertices - a.vertices.new_tensor(man.rest_vertices)).abs().max() > 0.02


def test_smpl_npz_env_and_errors(man, smpl_file, tmp_path, monkeypatch):
    data = _synthetic_smpl(man)
    npz = tmp_path / "SMPL_NEUTRAL.npz"
    np.savez(npz, **data)
    sb = SMPLBody(npz)
    assert np.allclose(sb.forward(torch.zeros(24, 3)).vertices.numpy(), man.rest_vertices, atol=1e-5)
    monkeypatch.setenv(body.SMPL_ENV, str(smpl_file.parent))  # a folder holding SMPL_NEUTRAL.pkl
    b1 = load_body("smpl")
    assert isinstance(b1, SMPLBody) and b1 is load_body("smpl", model_path=smpl_file)
    assert b1.mesh(torch.zeros(24, 3)).vertices.shape == (man.num_vertices, 3)
    bad = tmp_path / "bad.pkl"
    with open(bad, "wb") as f:
        pickle.dump({"v_template": data["v_template"]}, f)
    with pytest.raises(OohmgError, match="lacks"):
        SMPLBody(bad)
    with pytest.raises(OohmgError, match="NaN"):
        sb.forward(torch.full((24, 3), float("nan")))
