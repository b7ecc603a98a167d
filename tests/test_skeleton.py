import math

import pytest
import torch

from oohmg_lite import skeleton as sk
from oohmg_lite.rotations import axis_angle_to_matrix


def test_tree():
    assert len(sk.JOINT_NAMES) == len(sk.PARENTS) == 24
    assert sk.JOINT_NAMES[:3] == ["pelvis", "left_hip", "right_hip"]
    assert all(sk.PARENTS[j] < j for j in range(1, 24))
    assert [sk.JOINT_NAMES[j] for j in sk.BODY_JOINTS][0] == "left_hip"
    assert [sk.JOINT_NAMES[j] for j in sk.BODY_JOINTS][-1] == "right_wrist"


def test_rest_pose_frame_conventions():
    j = sk.rest_joints()
    name = sk.JOINT_INDEX
    assert j[name["head"], 1] > j[name["pelvis"], 1] > j[name["left_ankle"], 1]      # y up
    assert j[name["left_wrist"], 0] > 0.5 and j[name["right_wrist"], 0] < -0.5      # +x is the body's left (T-pose)
    assert j[name["left_foot"], 2] > j[name["left_ankle"], 2]                        # toes point to +z (facing)
    height = j[:, 1].max() - j[:, 1].min()
    assert 1.4 < height < 1.7  # joint span; with the skull and soles a ~1.7 m adult


def test_fk_rest_and_translation():
    pose = torch.zeros(3, 24, 3)
    trans = torch.tensor([[0.0, 1.0, 0.0]] * 3)
    out = sk.forward_kinematics(pose, trans)
    assert out.shape == (3, 24, 3)
    assert torch.allclose(out[0], sk.rest_joints() + trans[0])


def test_fk_bone_lengths_preserved_under_random_pose():
    torch.manual_seed(0)
    pose = torch.randn(10, 24, 3)
    j = sk.forward_kinematics(pose)
    rest = sk.rest_joints()
    for c in range(1, 24):
        p = sk.PARENTS[c]
        assert torch.allclose((j[:, c] - j[:, p]).norm(dim=-1), (rest[c] - rest[p]).norm().expand(10), atol=1e-5)


def test_fk_root_rotation_turns_whole_body():
    pose = torch.zeros(24, 3)
    pose[0] = torch.tensor([0.0, math.pi, 0.0])  # turn around: now facing -z, left hand at -x
    j = sk.forward_kinematics(pose)
    assert j[sk.JOINT_INDEX["left_wrist"], 0] < -0.5
    R = axis_angle_to_matrix(pose[0])
    assert torch.allclose(j, sk.rest_joints() @ R.T, atol=1e-5)


def test_fk_matrix_input_and_grad():
    pose = torch.zeros(24, 3, requires_grad=True)
    j = sk.forward_kinematics(pose)
    j[sk.JOINT_INDEX["left_wrist"], 1].backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0
    assert torch.allclose(sk.forward_kinematics(axis_angle_to_matrix(torch.zeros(24, 3))), sk.rest_joints())


def test_body_and_full_pose():
    body = torch.randn(5, 21, 3)
    full = sk.full_pose(body)
    assert full.shape == (5, 24, 3) and torch.equal(sk.body_pose(full), body)
    assert full[:, [0, 22, 23]].abs().sum() == 0


def test_mirror():
    torch.manual_seed(1)
    pose = torch.randn(4, 24, 3) * 0.5
    assert torch.allclose(sk.mirror_pose(sk.mirror_pose(pose)), pose)
    j, jm = sk.forward_kinematics(pose), sk.forward_kinematics(sk.mirror_pose(pose))
    flipped = j[:, sk.MIRROR] * torch.tensor([-1.0, 1.0, 1.0])
    assert torch.allclose(jm, flipped, atol=1e-5)


def test_bad_input():
    import pytest
    with pytest.raises(ValueError):
        sk.forward_kinematics(torch.zeros(23, 3))
    bad = torch.zeros(24, 3)
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        sk.forward_kinematics(bad)


def test_check_poses_is_the_one_pose_check():
    from oohmg_lite.errors import OohmgError
    from oohmg_lite.skeleton import check_poses
    assert check_poses([[[0.0] * 3] * 24]).shape == (1, 24, 3)                 # lists become float tensors
    assert check_poses(torch.zeros(2, 24, 3, dtype=torch.int64)).dtype == torch.float32
    assert check_poses(torch.zeros(24, 3), lead="N?").shape == (24, 3)
    assert check_poses(torch.zeros(4, 5, 24, 3), lead="...").shape == (4, 5, 24, 3)
    x = torch.zeros(3, 24, 3, requires_grad=True)
    assert check_poses(x) is x                                                     # no copy, gradients kept
    for bad, lead, msg in [(torch.zeros(0, 24, 3), "N", r"\(N, 24, 3\)"), (torch.zeros(24, 3), "T", r"\(T, 24, 3\)"),
                           (torch.zeros(2, 21, 3), "N", "full_pose"), (torch.zeros(2, 24, 3), "", r"\(24, 3\)"),
                           (torch.full((1, 24, 3), float("nan")), "N", "NaN"), ("a pose", "N", "numeric")]:
        with pytest.raises(OohmgError, match=msg):
            check_poses(bad, lead=lead)
