"""feet: the body stood on the floor, and a foot on the floor kept still by two-bone IK."""
import pytest
import torch

from oohmg_lite import data, feet
from oohmg_lite.errors import OohmgError
from oohmg_lite.motion_features import SOLE
from oohmg_lite.skeleton import FEET, forward_kinematics


def _walk():
    c = data.resample(data.load_clip("walk"), 20.0)
    return c.pose.float(), c.trans.float()


def _skating(joints):
    f = joints[:, list(FEET)]
    on = (f[1:, :, 1] < feet.CONTACT_HEIGHT_M) & (f[:-1, :, 1] < feet.CONTACT_HEIGHT_M)
    return (f[1:, :, [0, 2]] - f[:-1, :, [0, 2]]).norm(dim=-1)[on]


def test_ground_lifts_a_sunken_body_and_leaves_a_jump_alone():
    pose, trans = _walk()
    sunk = trans.clone()
    sunk[:, 1] -= 0.12
    sunk[10:15, 1] += 0.5                              # five frames in the air, 0.38 m above the walk
    out = feet.ground(pose, sunk)
    low = forward_kinematics(pose, out)[..., 1].amin(-1)
    air = torch.zeros(len(pose), dtype=torch.bool)
    air[10:15] = True
    assert float((low[~air] - SOLE).abs().max()) < 1e-5   # on the floor, not below it, not above it
    assert torch.equal(out[air], sunk[air])               # a frame above the floor is not pulled down
    assert torch.equal(out[:, [0, 2]], sunk[:, [0, 2]])   # only the height changes


def test_two_bone_ik_reaches_what_the_leg_can_reach():
    """Random legs and targets 5 cm away: the ankle lands on the target wherever the target is within the
    leg's length, and the hip stays where it was."""
    g = torch.Generator().manual_seed(0)
    pose = 0.3 * torch.randn(200, 24, 3, generator=g)
    pose[:, 4, 0] = pose[:, 4, 0].abs() + 0.3           # knees bent forwards, as knees bend
    J, G = forward_kinematics(pose, return_transforms=True)
    hip, knee, ankle, _ = feet.LEGS[0]
    H, K, A = J[:, hip], J[:, knee], J[:, ankle]
    target = A + 0.05 * torch.randn(200, 3, generator=g)
    bend, turn = feet._two_bone(H, K, A, target, G[:, knee][..., 0])
    new_ankle = H + (turn @ ((K - H) + (bend @ (A - K)[..., None])[..., 0])[..., None])[..., 0]
    reach = (target - H).norm(dim=-1) < (K - H).norm(dim=-1) + (A - K).norm(dim=-1) - 1e-3
    assert int(reach.sum()) > 100
    assert float((new_ankle - target).norm(dim=-1)[reach].max()) < 1e-4


def test_lock_feet_stops_a_sliding_foot_and_touches_nothing_else():
    """The walk clip made to glide forward at 0.5 m/s on top of its own travel: its feet slide on the
    floor. Locked, a foot on the floor moves less than 5 mm a frame (3 mm measured, at the first frame of a
    stretch on the floor) and 0.5 mm on average; the pelvis, the spine, the arms and the head are exactly
    as they were."""
    pose, trans = _walk()
    trans = feet.ground(pose, trans)
    glide = trans.clone()
    glide[:, 2] += 0.5 * torch.arange(len(pose)) / 20.0
    before = forward_kinematics(pose, glide)
    out = feet.lock_feet(pose, glide)
    after = forward_kinematics(out, glide)
    assert float(_skating(before).mean()) > 0.02
    assert float(_skating(after).max()) < 5e-3 and float(_skating(after).mean()) < 5e-4
    legs = [j for leg in feet.LEGS for j in leg[:3]]       # hips, knees and ankles may turn
    rest = [j for j in range(24) if j not in legs]
    assert torch.allclose(out[:, rest], pose[:, rest], atol=1e-5)
    placed = [j for j in range(24) if j not in [k for leg in feet.LEGS for k in leg[1:]]]  # all but knee, ankle, foot
    assert torch.allclose(after[:, placed], before[:, placed], atol=1e-5)
    # the leg is still a leg: bone lengths do not change
    for hip, knee, ankle, foot in feet.LEGS:
        for a, b in ((hip, knee), (knee, ankle), (ankle, foot)):
            assert torch.allclose((after[:, a] - after[:, b]).norm(dim=-1), (before[:, a] - before[:, b]).norm(dim=-1),
                                  atol=1e-5)


def test_lock_feet_keeps_the_legs_of_key_frames():
    """A prompt's key frames keep their legs: a stretch on the floor that holds keys is pinned where the
    foot is at each key (cut halfway between two keys, the weight dipping to 0 at the cut), not where it is
    slowest. Before this, a stand at frame 0 followed by a squat had its frame-0 feet moved 0.44 m (the
    playground test). Between the keys the feet are still held, but where the glide moved a key's foot
    the foot must travel from one key's place to the next: mean foot skating 0.016 m a frame with keys at
    the start, middle and end, against 0.025 unlocked (and under 0.0005 locked without keys)."""
    pose, trans = _walk()
    trans = feet.ground(pose, trans)
    glide = trans.clone()
    glide[:, 2] += 0.5 * torch.arange(len(pose)) / 20.0
    before = forward_kinematics(pose, glide)
    keys = [0, len(pose) // 2, len(pose) - 1]
    free, kept = feet.lock_feet(pose, glide), feet.lock_feet(pose, glide, keys=keys)
    moved = (forward_kinematics(free, glide) - before)[keys].norm(dim=-1).amax()
    assert float(moved) > 0.01                               # without keys the key frames' feet are moved ...
    after = forward_kinematics(kept, glide)
    assert float((after - before)[keys].norm(dim=-1).amax()) < 1e-3   # ... with them, they stay
    assert float(_skating(after).mean()) < 0.75 * float(_skating(before).mean())
    w, _ = feet._pins(before[:, feet.LEGS[0][3]], feet.CONTACT_HEIGHT_M, 3, keys)
    assert 0 <= float(w.min()) and float(w.max()) <= 1


def test_clean_feet_of_a_still_motion_is_nearly_nothing():
    pose, trans = _walk()
    still_pose = pose[:1].expand(30, -1, -1).clone()
    still = feet.ground(still_pose, trans[:1].expand(30, -1).clone())
    p, t = feet.clean_feet(still_pose, still)
    assert torch.allclose(t, still) and torch.allclose(p, still_pose, atol=1e-4)


@pytest.mark.parametrize("pose,trans,needle", [
    (torch.zeros(5, 21, 3), torch.zeros(5, 3), "pose must have shape"),
    (torch.zeros(5, 24, 3), torch.zeros(4, 3), "trans must have shape"),
    (torch.full((5, 24, 3), float("nan")), torch.zeros(5, 3), "NaN"),
])
def test_bad_motions_are_named(pose, trans, needle):
    for fn in (feet.ground, feet.lock_feet, feet.clean_feet):
        with pytest.raises(OohmgError, match=needle):
            fn(pose, trans)
