"""The VPoser-style pose prior: shapes, valid rotations, the shipped weights, the In-distrib. metric."""
import math

import pytest
import torch

from oohmg_lite import data, prior
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix, rotation_6d_to_matrix
from oohmg_lite.skeleton import JOINT_INDEX, forward_kinematics




@pytest.fixture(scope="module")
def shipped():
    return prior.load_prior()


@pytest.fixture(scope="module")
def mocap_body():
    bank = data.mocap_poses()
    return bank[:: max(1, len(bank) // 500), 1:22]


def test_shapes_and_valid_rotations():
    torch.manual_seed(0)
    m = prior.PosePrior(prior.PriorConfig.quick()).eval()
    x = 0.3 * torch.randn(7, 21, 3)
    q = m.encode(x)
    assert q.loc.shape == (7, 32) and bool((q.scale > 0).all())
    z = torch.randn(7, 32)
    d6 = m.decode(z)
    assert d6.shape == (7, 21, 6)
    R = rotation_6d_to_matrix(d6)
    eye = torch.eye(3).expand_as(R)
    assert (R @ R.transpose(-1, -2) - eye).abs().max() < 1e-5
    assert (torch.linalg.det(R) - 1).abs().max() < 1e-5
    aa = m.decode_axis_angle(z)
    assert aa.shape == (7, 21, 3)
    assert (axis_angle_to_matrix(aa) - R).abs().max() < 1e-4
    # 6D, axis-angle and matrix inputs are the same pose.
    mu3 = m.encode(x).mean
    mu33 = m.encode(axis_angle_to_matrix(x)).mean
    assert (mu3 - mu33).abs().max() < 1e-4
    assert m.reconstruction_error(x).shape == (7,)
    assert m.initial_pose().shape == (24, 3)


def test_bad_input_raises():
    m = prior.PosePrior(prior.PriorConfig.quick())
    with pytest.raises(OohmgError, match="21"):
        m.encode(torch.zeros(3, 24, 3))
    with pytest.raises(OohmgError, match="latent"):
        m.decode(torch.zeros(3, 31))
    with pytest.raises(OohmgError, match="NaN"):
        m.reconstruction_error(torch.full((2, 21, 3), float("nan")))
    with pytest.raises(OohmgError, match="space"):
        m.reconstruction_error(torch.zeros(2, 21, 3), space="vertices")


def test_shipped_prior_is_frozen_and_small(shipped):
    assert not any(p.requires_grad for p in shipped.parameters())
    assert not shipped.training
    from oohmg_lite.assets import asset_path
    assert asset_path(prior.PRIOR_ASSET).stat().st_size < 3e6


def test_initial_pose_is_standing(shipped):
    """Decoding the zero latent (the motion prompt's initial pose) gives an upright body."""
    pose = shipped.initial_pose()
    assert float(pose[0].abs().max()) == 0.0 and float(pose[22:].abs().max()) == 0.0
    j = forward_kinematics(pose)
    pelvis, head = j[JOINT_INDEX["pelvis"], 1], j[JOINT_INDEX["head"], 1]
    feet = j[[JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 1]
    assert float(head - pelvis) > 0.45       # rest pose: 0.61 m
    assert float(feet.max() - pelvis) < -0.6  # rest pose: -0.85 m; a squat would be about -0.4
    hands = j[[JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]], 1]
    assert float(hands.max()) < float(head)


def test_in_distrib_metric_separates_mocap_from_noise(shipped, mocap_body):
    g = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(500, 21, 3, generator=g), dim=-1)
    angle = math.pi * torch.rand(500, 21, 1, generator=g)
    noise = axis * angle                                   # uniform-ish random rotations per joint
    e_mocap = shipped.reconstruction_error(mocap_body).mean()
    e_noise = shipped.reconstruction_error(noise).mean()
    assert float(e_mocap) < 0.05                            # metres; measured ~0.02
    assert float(e_noise) > 4 * float(e_mocap)              # measured ~0.2
    r_mocap = shipped.reconstruction_error(mocap_body, space="rotation").mean()
    r_noise = shipped.reconstruction_error(noise, space="rotation").mean()
    assert float(r_noise) > 4 * float(r_mocap)


def test_quick_training_loss_falls(tmp_path, one_thread):
    model = prior.train_prior(quick=True, out=tmp_path / "p.pt", progress=False)
    h = model.history
    assert len(h["loss"]) >= 3
    assert h["loss"][-1] < 0.7 * h["loss"][0]
    assert h["joints"][-1] < h["joints"][0]
    loaded = prior.load_prior(tmp_path / "p.pt")
    x = data.mocap_poses()[:20, 1:22]
    assert torch.allclose(loaded.reconstruction_error(x), model.reconstruction_error(x), atol=1e-6)
    from oohmg_lite.train import read_weights
    assert read_weights(tmp_path / "p.pt")["meta"]["train_s"] > 0      # the manifest records how long it took


def test_fold_root_gives_the_prior_forward_bends():
    """The prior sees root-identity poses. Dropping the root of a concept pose that tilts its pelvis (the
    shipped prior's pools) leaves no forward bend among them; ``fold_root`` (the teacher's and TPA's way)
    keeps them, and leaves the other concepts. scripts/probe_prior_fold.py measures what it changes."""
    from oohmg_lite.captions import concepts
    from oohmg_lite.rotations import matrix_to_axis_angle
    from oohmg_lite.skeleton import full_pose

    def counts(fold):
        pools = prior.training_poses(0, n_concept=20, fold_root=fold)
        shown = concepts(forward_kinematics(full_pose(matrix_to_axis_angle(pools["concept"]))))
        return {c: sum(c in s for s in shown) for c in ("bend forward", "squat", "arms up", "kneel", "lean back")}

    dropped, folded = counts(False), counts(True)
    assert dropped["bend forward"] == 0
    assert folded["bend forward"] >= 30          # 20 each of bend forward and touch toes drawn; measured 36
    for c in ("squat", "arms up", "kneel", "lean back"):
        assert folded[c] >= 10 and abs(folded[c] - dropped[c]) <= 2, c
