import math

import pytest
import torch

from oohmg_lite import rotations as rot

torch.manual_seed(0)


def random_aa(n, max_angle=math.pi - 1e-3):
    axis = torch.nn.functional.normalize(torch.randn(n, 3), dim=-1)
    return axis * torch.rand(n, 1) * max_angle


def test_axis_angle_matrix_round_trip():
    aa = random_aa(2000)
    back = rot.matrix_to_axis_angle(rot.axis_angle_to_matrix(aa))
    assert torch.allclose(back, aa, atol=1e-4)


def test_matrices_are_rotations():
    R = rot.axis_angle_to_matrix(random_aa(500))
    eye = torch.eye(3).expand_as(R)
    assert torch.allclose(R @ R.transpose(-1, -2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(500), atol=1e-5)


def test_known_rotation():
    R = rot.axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)


@pytest.mark.parametrize("convention", ["rows", "columns"])
def test_6d_round_trip_and_conventions(convention):
    R = rot.axis_angle_to_matrix(random_aa(1000))
    d6 = rot.matrix_to_rotation_6d(R, convention)
    assert d6.shape == (1000, 6)
    assert torch.allclose(rot.rotation_6d_to_matrix(d6, convention), R, atol=1e-5)
    # rows keeps R[:2, :], columns keeps R[:, :2]
    ref = R[:, :2, :] if convention == "rows" else R.transpose(-1, -2)[:, :2, :]
    assert torch.allclose(d6, ref.reshape(1000, 6))


def test_conventions_differ_and_transpose():
    R = rot.axis_angle_to_matrix(random_aa(10))
    rows, cols = rot.matrix_to_rotation_6d(R, "rows"), rot.matrix_to_rotation_6d(R, "columns")
    assert (rows - cols).abs().max() > 0.1
    assert torch.allclose(rot.matrix_to_rotation_6d(R.transpose(-1, -2), "columns"), rows)


def test_6d_from_arbitrary_numbers_is_a_rotation():
    R = rot.rotation_6d_to_matrix(torch.randn(100, 6) * 3)
    assert torch.allclose(torch.linalg.det(R), torch.ones(100), atol=1e-5)


def test_batch_shapes():
    aa = torch.randn(2, 3, 24, 3)
    assert rot.axis_angle_to_matrix(aa).shape == (2, 3, 24, 3, 3)
    assert rot.axis_angle_to_rotation_6d(aa).shape == (2, 3, 24, 6)
    assert rot.rotation_6d_to_axis_angle(rot.axis_angle_to_rotation_6d(aa)).shape == (2, 3, 24, 3)


@pytest.mark.parametrize("aa0", [[0.0, 0.0, 0.0], [0.0, math.pi - 1e-4, 0.0], [1e-9, 0, 0]])
def test_gradients_finite_at_identity_and_half_turn(aa0):
    aa = torch.tensor(aa0, requires_grad=True)
    R = rot.axis_angle_to_matrix(aa)
    back = rot.matrix_to_axis_angle(R)
    d6 = rot.matrix_to_rotation_6d(R)
    (R.sum() + back.sum() + rot.rotation_6d_to_matrix(d6).sum()).backward()
    assert torch.isfinite(aa.grad).all()


def test_gradient_at_identity_matches_finite_difference():
    # d(R v)/d(aa) at 0 is -[v]_x: check one column numerically.
    v = torch.tensor([0.3, -0.2, 0.9])
    aa = torch.zeros(3, requires_grad=True)
    (rot.axis_angle_to_matrix(aa) @ v)[0].backward()
    assert torch.allclose(aa.grad, torch.tensor([0.0, v[2], -v[1]]), atol=1e-6)


def test_half_turn_round_trip():
    for axis in torch.eye(3):
        aa = axis * math.pi
        R = rot.axis_angle_to_matrix(aa)
        back = rot.axis_angle_to_matrix(rot.matrix_to_axis_angle(R))
        assert torch.allclose(back, R, atol=1e-5)


def test_bad_shapes_and_convention():
    with pytest.raises(ValueError):
        rot.axis_angle_to_matrix(torch.zeros(4, 2))
    with pytest.raises(ValueError):
        rot.matrix_to_rotation_6d(torch.eye(3), "diagonal")


def test_slerp_endpoints_and_midpoint():
    R0 = rot.axis_angle_to_matrix(torch.zeros(3))
    R1 = rot.axis_angle_to_matrix(torch.tensor([0.0, 1.2, 0.0]))
    mid = rot.slerp_matrix(R0, R1, torch.tensor(0.5))
    assert torch.allclose(rot.matrix_to_axis_angle(mid), torch.tensor([0.0, 0.6, 0.0]), atol=1e-5)
    assert torch.allclose(rot.slerp_matrix(R0, R1, torch.tensor(1.0)), R1, atol=1e-5)
