"""Pose prompts (supplementary Sec. 2.2): key frames, masks, texts through a generator, the initial pose."""
import pytest
import torch

from oohmg_lite import prompts as P
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import full_pose


class FakeGenerator:
    """Stands in for the text-to-pose generator: a fixed body pose per text, calls recorded."""

    def __init__(self):
        self.calls = []

    def __call__(self, texts):
        self.calls.append(list(texts))
        out = torch.stack([torch.full((21, 3), 0.01 * len(t)) for t in texts])
        return out  # (N, 21, 3) body poses: the prompt fills in root and hands


def test_pose_prompt_puts_one_pose_in_the_middle():
    pose = 0.1 * torch.randn(24, 3, generator=torch.Generator().manual_seed(0))
    p = P.pose_prompt(pose, T=60)
    assert list(p.keys) == [30] and p.keys[30].source == "given"
    m = p.mask()
    assert m.dtype == torch.bool and m.shape == (60,) and m.sum() == 1 and m[30]
    k = p.known_poses()
    assert k.shape == (60, 24, 3) and torch.equal(k[30], pose)
    assert k[:30].abs().sum() == 0 and k[31:].abs().sum() == 0
    assert P.pose_prompt(pose, T=7).mask().nonzero().item() == 3


def test_texts_go_through_the_generator_in_one_batch():
    g = FakeGenerator()
    p = P.fore_middle_post("arms up", "squat", "a kick", T=60, generator=g)
    assert g.calls == [["arms up", "squat", "a kick"]]
    assert list(p.keys) == [10, 30, 50]
    k = p.keys[30]
    assert k.source == "text" and k.text == "squat" and not k.use_root
    assert torch.allclose(k.pose, full_pose(torch.full((21, 3), 0.05)))
    assert k.pose[0].abs().sum() == 0  # root at identity
    assert P.fore_middle_post("a", "b", "c", T=12, generator=g).mask().nonzero().flatten().tolist() == [2, 6, 10]
    # root_mask: only the given poses keep their root orientation
    mixed = P.from_keys([(0, torch.zeros(24, 3)), (9, "wave")], T=10, generator=g)
    assert mixed.root_mask().nonzero().flatten().tolist() == [0]


def test_with_initial_pose_adds_frame_zero():
    g = FakeGenerator()
    p = P.pose_prompt("jump", T=40, generator=g)
    init = 0.2 * torch.ones(24, 3)
    q = P.with_initial_pose(p, init)
    assert list(q.keys) == [0, 20] and q.keys[0].source == "initial pose"
    assert torch.equal(q.known_poses()[0], init) and q.mask().sum() == 2
    assert list(p.keys) == [20]  # the original is not changed
    with pytest.raises(OohmgError, match="frame 0"):
        P.with_initial_pose(q, init)


def test_repr_is_a_timeline():
    g = FakeGenerator()
    p = P.with_initial_pose(P.pose_prompt("arms up", T=60, generator=g), torch.zeros(24, 3))
    r = repr(p)
    assert r.startswith("PosePrompt(T=60): [init@0]")
    assert "[arms up@30]" in r
    # dots stand for the masked frames: 29 between the keys -> 8 dots, 29 after -> 8 dots
    assert r == "PosePrompt(T=60): [init@0]........[arms up@30]........"
    # a long prompt (a walk's keys every half step) lists its first and last five keys and counts the rest
    many = P.PosePrompt(300, {f: P.Key(torch.zeros(24, 3), text=f"k{f}", source="text") for f in range(0, 300, 10)})
    r = repr(many)
    assert r.count("[k") == 10 and "...(20 more keys)..." in r and "[k290@290]" in r and len(r) < 200


def test_validation():
    pose = torch.zeros(24, 3)
    with pytest.raises(OohmgError, match="outside"):
        P.from_keys([(60, pose)], T=60)
    with pytest.raises(OohmgError, match="outside"):
        P.from_keys([(-1, pose)], T=60)
    with pytest.raises(OohmgError, match="duplicate"):
        P.from_keys([(5, pose), (5, pose)], T=60)
    with pytest.raises(OohmgError, match="at least 2 frames"):
        P.pose_prompt(pose, T=1)
    with pytest.raises(OohmgError, match="generator="):
        P.pose_prompt("a text without a generator")
    with pytest.raises(OohmgError, match=r"\(24, 3\)"):
        P.pose_prompt(torch.zeros(23, 3))
    with pytest.raises(OohmgError, match="must return"):
        P.pose_prompt("x", generator=lambda texts: torch.zeros(5, 24, 3))
    with pytest.raises(OohmgError, match="integers"):
        P.from_keys([(2.5, pose)], T=10)


def test_prompt_timeline_makes_a_thumbnail_per_key():
    from oohmg_lite.classroom.viz import prompt_timeline
    g = FakeGenerator()
    p = P.with_initial_pose(P.fore_middle_post("a", "b", "c", T=30, generator=g), torch.zeros(24, 3))
    ax = prompt_timeline(p)
    assert len(ax.child_axes) == 4  # one skeleton inset per key
    assert [t.get_text() for t in ax.texts] == ["init", "a", "b", "c"]
    assert ax.get_xlim()[0] < 0 < 29 < ax.get_xlim()[1]


def test_default_initial_pose_is_the_prior_zero_latent():
    from oohmg_lite import prior
    try:
        want = prior.load_prior().initial_pose()
    except OohmgError as e:  # the shipped prior is trained by another stage
        pytest.skip(f"no shipped prior: {e}")
    q = P.with_initial_pose(P.pose_prompt(torch.zeros(24, 3), T=20))
    assert torch.allclose(q.keys[0].pose, want) and q.keys[0].pose.abs().sum() > 0


# ------------------------------------------------------------------------------------------- the root path
def _step_and_held():
    """A mocap frame that is a step (the walk clip's) and one that is not (standing at rest), root at identity."""
    from oohmg_lite import data
    from oohmg_lite.prompts import is_step
    walk = data.resample(data.load_clip("walk"), 20.0).pose.clone()
    walk[:, 0] = 0
    step = walk[is_step(walk)][0]
    return step, torch.zeros(24, 3)


def test_is_step_tells_a_step_from_a_held_pose():
    from oohmg_lite.prompts import is_step
    step, held = _step_and_held()
    assert is_step(torch.stack([step, held])).tolist() == [True, False]


def test_root_path_of_held_texts_is_still():
    """No text's pose is a step: speed 0 at every frame, and no key added."""
    from oohmg_lite.prompts import with_root_path
    step, held = _step_and_held()
    p = P.with_initial_pose(P.from_keys([(30, "hold it")], T=61, generator=lambda t: held[None].expand(len(t), -1, -1)),
                            held)
    q = with_root_path(p)
    assert q.root_velocity.shape == (61, 3) and float(q.root_velocity.abs().max()) == 0.0
    assert list(q.keys) == [0, 30] and "stays in place" in repr(q)


def test_root_path_of_a_step_walks_with_alternating_feet():
    """A step text: keys every half step from one step after the initial pose to the end, alternating the
    step, a passing pose (the foot behind lifted, the other planted), the mirrored step and the other
    passing pose; forward speed step_speed() once walking, 0 at the held start; a repeated step text is
    one walk, not a restart."""
    from oohmg_lite import skeleton
    from oohmg_lite.prompts import step_frames, step_speed, with_root_path
    step, held = _step_and_held()
    gen = lambda t: step[None].expand(len(t), -1, -1)  # noqa: E731
    p = P.with_initial_pose(P.from_keys([(30, "walking"), (90, "walking")], T=151, generator=gen), held)
    q = with_root_path(p)
    n = step_frames(step)
    assert 6 <= n <= 30
    frames = list(q.keys)
    assert frames[0] == 0 and n <= frames[1] <= n + n // 2 + 1     # walking starts one step after the start
    assert len(frames) > 150 / n                            # about two keys a step, to the end
    gaps = torch.tensor(frames[1:]).diff()
    assert int(gaps.min()) >= n // 2 and int(gaps.max()) <= n // 2 + 1
    # the feet alternate: which ankle is ahead flips every second key past the start
    j = skeleton.root_relative_joints(torch.stack([q.keys[f].pose for f in frames[1:]]))
    ahead = torch.sign(j[:, 7, 2] - j[:, 8, 2])
    steps_only = ahead[::2]
    assert bool((steps_only[1:] != steps_only[:-1]).all())
    # passing poses: one foot lifted while the other stays low (world heights, standing on the lowest joint)
    world = skeleton.forward_kinematics(torch.stack([q.keys[f].pose for f in frames[2::2]]))
    feet = world[:, [10, 11], 1] - world[..., 1].amin(-1, keepdim=True)
    assert bool(((feet.max(-1).values - feet.min(-1).values) > 0.03).float().mean() > 0.8)
    v = q.root_velocity
    assert float(v[0, 1]) == 0.0 and abs(float(v[-1, 1]) - step_speed()) < 1e-6
    assert float(v[:, 0].abs().max()) == 0.0 and float(v[:, 2].abs().max()) == 0.0
    assert 0.3 < step_speed() < 2.0                          # a walking pace (measured 0.84 m/s)
    assert "travels" in repr(q)


def test_given_poses_keep_their_keys_and_a_path_can_be_given():
    from oohmg_lite.prompts import with_root_path
    step, held = _step_and_held()
    p = P.from_keys([(10, step), (40, held)], T=50)
    q = with_root_path(p)
    assert list(q.keys) == [10, 40] and float(q.root_velocity.abs().max()) == 0.0
    v = torch.zeros(50, 3)
    v[:, 1] = 1.0
    assert torch.equal(with_root_path(p, v).root_velocity, v)
    with pytest.raises(OohmgError, match=r"root_velocity must be a finite \(50, 3\)"):
        with_root_path(p, torch.zeros(49, 3))
    with pytest.raises(OohmgError, match="root_velocity must be a finite"):
        with_root_path(p, torch.full((50, 3), float("nan")))
    with pytest.raises(OohmgError, match="root_velocity must be a finite"):
        with_root_path(p, "fast")
    with pytest.raises(OohmgError, match="with_root_path takes a PosePrompt"):
        with_root_path("a prompt")
