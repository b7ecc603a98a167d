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
