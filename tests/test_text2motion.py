"""Text to motion end to end (supplementary Sec. 2.2): prompts completed by the shipped motion model.

Texts go through a fake generator (a fixed mocap pose per text) so that these tests measure the glue and
the motion model, not the text-to-pose network; one test uses the shipped generator.
"""
import pytest
import torch

from oohmg_lite import data, motion
from oohmg_lite import text2motion as t2m
from oohmg_lite.errors import OohmgError
from oohmg_lite.eval.metrics import root_relative_joints
from oohmg_lite.prior import load_prior
from oohmg_lite.prompts import PosePrompt, from_keys, pose_prompt

# Measured with the shipped lite motion model (mean per-joint error, root-relative joints, metres):
# three mocap keys at frames 8/30/52, 20 random draws: worst key 0.034 on average, 0.051 at most;
# the 26 text2pose.CONCEPT_PROMPTS texts: the text's pose at frame 30 0.056 mean / 0.095 max, the initial
# pose at frame 0 0.057 / 0.070. The thresholds leave room for a retrained model of the same quality.
KEY_THRESHOLD_M = 0.10
TEXT_KEY_THRESHOLD_M = 0.13
INIT_THRESHOLD_M = 0.10


def body_error(pose_a, pose_b):
    """Mean per-joint distance (metres) of the root-relative joints: ``(..., 24, 3)`` x2 -> ``(...)``."""
    return (root_relative_joints(pose_a) - root_relative_joints(pose_b)).norm(dim=-1).mean(-1)


@pytest.fixture(scope="module")
def model():
    return motion.load_motion_model()


@pytest.fixture(scope="module")
def bank():
    """Mocap frames (root at identity): real poses for keys."""
    return data.mocap_poses(fps=20)


class FakeGenerator:
    """list[str] -> (N, 24, 3): a mocap pose chosen by the text's characters (deterministic), calls recorded."""

    def __init__(self, bank):
        self.bank, self.calls = bank, []

    def __call__(self, texts):
        self.calls.append(list(texts))
        return self.bank[torch.tensor([sum(map(ord, t)) * 7 % len(self.bank) for t in texts])]


def test_prompt_features_follow_the_keys_root_rule(model, bank):
    """A given (24, 3) pose brings its root, a text's pose only its body: ``keys_to_features`` (tested by
    hand in test_motion_features) with ``Key.use_root``, the rule of ``complete_poses`` too."""
    from oohmg_lite.motion_features import BODY, ROOT, keys_to_features
    given = bank[200].clone()
    given[0] = torch.tensor([0.4, 0.0, 0.0])            # a tilted pelvis the motion should follow
    prompt = from_keys([(12, given), (40, "a person squatting down low")], T=50,
                       generator=FakeGenerator(bank))
    known, mask = t2m.prompt_features(prompt)
    assert mask[[12, 40], BODY].all() and mask[12, ROOT].all() and not mask[40, ROOT].any()
    assert mask.sum() == 2 * 126 + 6
    want = keys_to_features({12: given, 40: prompt.keys[40].pose}, 50, {12: True, 40: False})
    assert torch.equal(known, want[0]) and torch.equal(mask, want[1])
    m = t2m.generate_motion(prompt, model)
    pose, trans = model.complete_poses({12: given, 40: prompt.keys[40].pose[1:22]}, 50)
    assert torch.equal(m.pose, pose) and torch.equal(m.trans, trans)
    assert m.prompt is prompt and m.fps == model.config.fps


def test_key_frames_are_honoured(model, bank):
    frames = [8, 30, 52]
    poses = bank[[150, 700, 1200]]
    m = t2m.keys_to_motion(list(zip(frames, poses)), T=60, model=model, initial_pose=False)
    err = body_error(m.pose[frames], poses)
    assert float(err.max()) < KEY_THRESHOLD_M, err
    # ... and not because every frame is near every key: a key's pose is far from the other keys' frames.
    other = body_error(m.pose[[frames[1], frames[2], frames[0]]], poses)
    assert float(other.min()) > 2 * float(err.max()), (other, err)


def test_the_initial_pose_is_at_frame_0_by_default(model, bank):
    g = FakeGenerator(bank)
    init = load_prior().initial_pose()
    m = t2m.text_to_motion("kneeling on the ground", T=60, generator=g, model=model)
    assert sorted(m.prompt.keys) == [0, 30] and m.prompt.keys[0].source == "initial pose"
    assert torch.equal(m.prompt.keys[0].pose, init)
    assert float(body_error(m.pose[0], init)) < INIT_THRESHOLD_M
    bare = t2m.text_to_motion("kneeling on the ground", T=60, generator=g, model=model, initial_pose=False)
    assert sorted(bare.prompt.keys) == [30]
    assert not torch.equal(bare.pose, m.pose)


def test_texts_are_batched_and_shapes(model, bank):
    g = FakeGenerator(bank)
    texts = ["kneeling on the ground", "leaning backwards", "a person squatting down low"]
    ms = t2m.text_to_motion(texts, T=40, generator=g, model=model)
    assert g.calls == [texts] and len(ms) == 3
    for m, t in zip(ms, texts):
        assert m.pose.shape == (40, 24, 3) and m.trans.shape == (40, 3) and len(m) == 40
        assert m.joints().shape == (40, 24, 3) and m.prompt.keys[20].text == t
        assert abs(m.duration - 39 / 20) < 1e-9
    one = t2m.text_to_motion(texts[1], T=40, generator=g, model=model)
    assert torch.allclose(one.pose, ms[1].pose, atol=1e-5)     # a batch of 3 = three single calls
    pairs = t2m.generate_motions(texts, T=40, generator=g, model=model)
    assert all(torch.equal(p, m.pose) and torch.equal(tr, m.trans) for (p, tr), m in zip(pairs, ms))
    short = t2m.text_to_motion("leaning backwards", T=2, generator=g, model=model)
    assert short.pose.shape == (2, 24, 3)
    pose, trans = short                                        # unpacks like a (pose, trans) pair
    assert pose is short.pose and trans is short.trans


def test_joints_are_world_frame_y_up(model, bank):
    m = t2m.keys_to_motion([(30, bank[0])], T=60, model=model)
    j = m.joints()
    assert torch.allclose(j[:, 0], m.trans, atol=1e-6)        # the pelvis is at trans
    head, feet = j[:, 15, 1], j[:, [10, 11], 1].min(-1).values
    assert float((head - feet).min()) > 1.0                    # standing: the head is a metre above the feet
    assert float(feet.mean()) < 0.2                            # near the floor y = 0


def test_determinism_and_seeds(model, bank):
    g = FakeGenerator(bank)
    a = t2m.text_to_motion("leaning backwards", generator=g, model=model)
    b = t2m.text_to_motion("leaning backwards", generator=g, model=model)
    assert torch.equal(a.pose, b.pose) and torch.equal(a.trans, b.trans)
    s1 = t2m.text_to_motion("leaning backwards", generator=g, model=model, seed=1)
    s1b = t2m.text_to_motion("leaning backwards", generator=g, model=model, seed=1)
    s2 = t2m.text_to_motion("leaning backwards", generator=g, model=model, seed=2)
    assert torch.equal(s1.pose, s1b.pose)
    # Other seeds, other motions -- barely: the shipped model's residual is gated and penalised, so the
    # latent moves the body by about 1 mm per joint (measured 0.9 mm between seeds 1 and 2); 0 if ignored.
    assert float(body_error(s1.pose, s2.pose).mean()) > 2e-4 and float(body_error(s1.pose, a.pose).mean()) > 2e-4


def test_pose_variety(bank):
    held = bank[300][None].expand(20, 24, 3).clone()
    assert t2m.pose_variety(held) == pytest.approx(0.0, abs=1e-7)
    walk = data.resample(data.load_clip("cartwheel"), 20)
    v = t2m.pose_variety((walk.pose, walk.trans))
    assert 0.1 < v < 1.0                                       # a cartwheel changes the body a lot
    two = torch.stack([bank[0], bank[900]])
    assert t2m.pose_variety(two) == pytest.approx(float(body_error(bank[0], bank[900])), rel=1e-5)
    with pytest.raises(OohmgError):
        t2m.pose_variety(bank[:1])


def test_complete_kp_places_the_poses(model, bank):
    c = bank[[100, 800]]
    m = t2m.complete_kp(c, T=60, model=model)
    assert sorted(m.prompt.keys) == [20, 40]
    assert float(body_error(m.pose[[20, 40]], c).max()) < KEY_THRESHOLD_M


def test_save_bvh(model, bank, tmp_path):
    from oohmg_lite.export import read_bvh
    m = t2m.keys_to_motion([(10, bank[5])], T=20, model=model)
    p = m.save(tmp_path / "m.bvh")
    names, parents, offsets, fps, pose, trans = read_bvh(p)
    assert fps == pytest.approx(20.0) and pose.shape[0] == 20
    assert torch.allclose(trans, m.trans, atol=1e-4)
    with pytest.raises(OohmgError, match="suffix"):
        m.save(tmp_path / "m.txt")


def test_bad_input_raises_oohmg_error(model, bank):
    g = FakeGenerator(bank)
    cases = [
        (lambda: t2m.keys_to_motion([(60, bank[0])], T=60, model=model), "outside"),
        (lambda: t2m.keys_to_motion([(-1, bank[0])], T=60, model=model), "outside"),
        (lambda: t2m.keys_to_motion([(5, "  ")], T=60, generator=g, model=model), "empty"),
        (lambda: t2m.keys_to_motion([5, bank[0]], T=60, model=model), "pair"),
        (lambda: t2m.keys_to_motion([(5, bank[0]), (5, bank[1])], T=60, model=model), "duplicate"),
        (lambda: t2m.text_to_motion("", generator=g, model=model), "empty"),
        (lambda: t2m.text_to_motion([], generator=g, model=model), "empty list"),
        (lambda: t2m.text_to_motion([3], generator=g, model=model), "must be a string"),
        (lambda: t2m.text_to_motion("x" * 1001, generator=g, model=model), "limit is 1000"),   # texts.check_texts
        (lambda: t2m.keys_to_motion([(5, "\u200b")], T=60, generator=g, model=model), "invisible"),
        (lambda: t2m.text_to_motion("arms up", T=1, generator=g, model=model), r"\[2, 1201\]"),
        (lambda: t2m.text_to_motion("arms up", T=1202, generator=g, model=model), r"\[2, 1201\]"),
        (lambda: t2m.text_to_motion("arms up", T=30.0, generator=g, model=model), "integer"),
        (lambda: t2m.text_to_motion("arms up", fps=30, generator=g, model=model), "20 fps"),
        (lambda: t2m.text_to_motion("arms up", generator=lambda t: torch.zeros(5, 24, 3), model=model), "generator"),
        (lambda: t2m.text_to_motion("arms up", generator=g, model=model, seed=1.5), "seed"),
        (lambda: t2m.generate_motion("arms up", model), "PosePrompt"),
        (lambda: t2m.generate_motion(PosePrompt(1202, {}), model), r"\[2, 1201\]"),
        (lambda: t2m.generate_motion(PosePrompt(30, {}), model), "no key poses"),
    ]
    for fn, match in cases:
        with pytest.raises(OohmgError, match=match):
            fn()


def test_shipped_text_to_pose_end_to_end(model):
    from oohmg_lite.text2pose import load_text2pose
    gen = load_text2pose()
    texts = ["a person squatting down low", "someone raising the left hand high"]
    ms = t2m.text_to_motion(texts, model=model)               # the default generator is the shipped one
    want = gen.generate(texts)
    for m, w in zip(ms, want):
        assert torch.equal(m.prompt.keys[30].pose, w)
        assert float(body_error(m.pose[30], w)) < TEXT_KEY_THRESHOLD_M
        assert float(body_error(m.pose[0], m.prompt.keys[0].pose)) < INIT_THRESHOLD_M


# ------------------------------------------------------------------------------------------ any length
def _speed_acc(joints, fps=20.0):
    """Per-frame mean joint speed (m/s, frames 1..T-1) and acceleration (m/s^2, frames 1..T-2)."""
    v = (joints[1:] - joints[:-1]).norm(dim=-1).mean(-1) * fps
    a = (joints[2:] - 2 * joints[1:-1] + joints[:-2]).norm(dim=-1).mean(-1) * fps * fps
    return v, a


@pytest.fixture(scope="module")
def mocap_range():
    """Per-frame mean joint speed and acceleration over the 15 mocap clips at 20 fps: the max speed, the
    max and the mean acceleration (measured: 4.9 m/s, 69 and 11.6 m/s^2)."""
    from oohmg_lite.skeleton import forward_kinematics
    vs, acs = [], []
    for c in data.load_clips():
        r = data.resample(c, 20.0)
        v, a = _speed_acc(forward_kinematics(r.pose, r.trans))
        vs.append(v)
        acs.append(a)
    return float(torch.cat(vs).max()), float(torch.cat(acs).max()), float(torch.cat(acs).mean())


@pytest.mark.parametrize("keys_from", ["walk", "random"])
def test_long_motion_keys_anywhere_and_no_seam(model, bank, mocap_range, keys_from):
    """30 s, body keys every 30 frames (walk frames back and forth, or random mocap poses) and one near the
    end: every key honoured; at the window seams (where a window starts and where the previous one ends,
    2 frames either side; the keys sit 15 frames away) joint speed and acceleration stay in the mocap's
    range and their mean under the mocap's mean (measured at the seams, walk / random: 0.8 / 1.9 m/s,
    6 / 12 m/s^2 max, 1.4 / 3.0 mean, as on the other frames; the key frames themselves reach 85-190
    m/s^2, the model's own snap to a key, one window or many)."""
    T = 601
    frames = list(range(15, T - 10, 30)) + [T - 2]
    if keys_from == "walk":
        walk = data.resample(data.load_clip("walk"), 20.0).pose
        i, d, idx = 0, 4, []
        for _ in frames:
            idx.append(i)
            if not 0 <= i + d < len(walk):
                d = -d
            i += d
        poses = walk[idx]
    else:
        poses = bank[torch.randint(0, len(bank), (len(frames),), generator=torch.Generator().manual_seed(0))]
    m = t2m.keys_to_motion([(f, p[1:22]) for f, p in zip(frames, poses)], T=T, model=model, initial_pose=False)
    assert m.pose.shape == (T, 24, 3) and m.trans.shape == (T, 3) and torch.isfinite(m.trans).all()
    err = body_error(m.pose[frames], poses)
    assert float(err.mean()) < KEY_THRESHOLD_M and float(err.max()) < 2 * KEY_THRESHOLD_M
    v, a = _speed_acc(m.joints())
    W = model.config.window
    starts = motion.window_starts(T, W, 30)
    assert len(starts) == 20
    seams = sorted({s + d for s in starts[1:] for d in range(-2, 3)} | {s + W + d for s in starts[:-1] for d in range(-2, 3)})
    seams = [t - 1 for t in seams if 1 <= t < T - 1]
    vmax, amax, amean = mocap_range
    assert float(v[seams].max()) < vmax and float(a[seams].max()) < amax
    assert float(a[seams].mean()) < amean
    assert float(t2m.pose_variety(m)) > 0.05         # it moves (0.07 walk, 0.2 random): frozen would pass trivially


def test_long_text_motion_holds_the_text_and_is_linear(model, bank, monkeypatch):
    """A text's pose in the middle of every 3-s stretch; windows of at most ``window`` frames, their
    number linear in the length (time and memory linear)."""
    calls = []
    gen = model.generate

    def counting(z, x, known, pad=None):
        calls.append(x.shape[1])
        return gen(z, x, known, pad)
    monkeypatch.setattr(model, "generate", counting)
    g = FakeGenerator(bank)
    for T in (300, 1200):
        calls.clear()
        m = t2m.text_to_motion("a person squatting down low", T=T, generator=g, model=model)
        assert len(m) == T and abs(m.duration - (T - 1) / 20) < 1e-9
        assert sorted(m.prompt.keys) == [0] + list(range(30, T, 60))
        want = m.prompt.keys[30].pose
        err = body_error(m.pose[list(range(30, T, 60))], want.expand(len(range(30, T, 60)), 24, 3))
        assert float(err.max()) < TEXT_KEY_THRESHOLD_M
        assert max(calls) <= model.config.window
        assert len(calls) == len(motion.window_starts(T, model.config.window, 30))
    assert len(calls) <= 4 * (300 // 30) + 1        # 1200 frames: about 4x the windows of 300, not 16x


def test_cli_long_motion_and_limit(tmp_path, capsys):
    """30 s at 30 fps from the CLI with a key near the end; 60 s + one frame is refused in one line,
    exit 2, nothing written; --help states the limit."""
    import json
    from oohmg_lite import cli
    assert cli.main(["motion", "--key", "0:standing still", "--key", "880:both arms raised", "--frames", "901",
                     "--fps", "30", "--jsonl"]) == 0
    o = json.loads(capsys.readouterr().out.splitlines()[0])
    assert len(o["joints"]) == 901 and o["fps"] == 30
    bvh = tmp_path / "x.bvh"
    for args in (["kick", "--frames", "1202"], ["kick", "--frames", "1802", "--fps", "30"], ["kick", "--frames", "1"]):
        assert cli.main(["motion", *args, "--bvh", str(bvh)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error:")
        assert not bvh.exists()
    assert cli.main(["motion", "kick", "--frames", "1801", "--fps", "30", "--method", "interpolation"]) == 0
    capsys.readouterr()
    assert cli.main(["motion", "kick", "--no-initial-pose", "--method", "interpolation"]) == 2
    assert "--no-initial-pose works with --method oohmg only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["motion", "--help"])
    assert f"at most {t2m.MAX_SECONDS:g} s" in capsys.readouterr().out.replace("\n", " ").replace("  ", " ")


def test_keys_on_window_borders_do_not_jump(model, mocap_range):
    """Text keys exactly where windows start (frames 30, 90, ...): the window before a key never saw it, so
    frames carried up to the key would have to jump onto it (measured before carrying only half the
    overlap: 10.6 m/s at the kneeling key; after: 2.9 m/s at most, the squat key's own snap)."""
    from oohmg_lite.text2pose import load_text2pose
    keys = [(30, "a person squatting down low"), (90, "a person with both arms raised above the head"),
            (150, "kneeling on the ground"), (210, "a person bending forward to touch the toes"),
            (270, "standing still with arms relaxed")]
    m = t2m.keys_to_motion(keys, T=301, generator=load_text2pose().generate, model=model)
    v, _ = _speed_acc(m.joints())
    assert float(v.max()) < mocap_range[0]


# ------------------------------------------------------------------------------------------- the root path
def _step_pose():
    from oohmg_lite.prompts import is_step
    walk = data.resample(data.load_clip("walk"), 20.0).pose.clone()
    walk[:, 0] = 0
    return walk[is_step(walk)][0]


def test_held_and_walking_texts_over_15_seconds(model, bank):
    """Issue 10 §2 on the shipped model, 15 s (301 frames): a text whose pose is held keeps its pelvis
    where it started (the root path gives speed 0 and the model keeps it), and the same without the
    root path wanders (the model alone moves the root at the data's mean speed); a step text walks with
    alternating feet (>= 8 lead swaps, >= 3 m; measured on the held-out texts 19-36 swaps, 12.6-15.6 m) and its
    feet do not slide beyond the mocap's own range (mean foot skating under 0.73 m/s, the mocap's worst
    clip; with ``feet.clean_feet`` the held-out walks measure 0.06-0.29), standing on the floor (the
    lowest joint's median height at most 3 cm above ``SOLE``, and never below it); without the clean-up
    its feet slide more (measured: 0.52 m/s of foot skating against 0.09: the clean-up keeps the legs of
    the walk's keys, every half step, as they are, and pins the feet between them)."""
    from oohmg_lite.eval.experiments import lead_swaps, root_motion_stats
    held = bank[0:1]
    step = _step_pose()[None]
    stay = t2m.text_to_motion("hold it", T=301, generator=lambda t: held, model=model)
    assert stay.prompt.root_velocity is not None
    assert root_motion_stats(stay.joints())["max_drift_m"] < 0.05
    wander = t2m.text_to_motion("hold it", T=301, generator=lambda t: held, model=model, root_path=False)
    assert wander.prompt.root_velocity is None
    assert root_motion_stats(wander.joints())["max_drift_m"] > 0.5
    walk = t2m.text_to_motion("walking", T=301, generator=lambda t: step, model=model)
    st = root_motion_stats(walk.joints())
    assert st["lead_swaps"] >= 8 and st["travel_m"] >= 3.0, st
    assert lead_swaps(walk.joints()) == st["lead_swaps"]
    assert st["foot_skating_m_s"] < 0.73, st
    from oohmg_lite.motion_features import SOLE
    assert SOLE - 1e-4 < st["floor_m"] < SOLE + 0.03, st         # measured 0.031 m; the mocap's clips 0.00-0.09
    raw = t2m.text_to_motion("walking", T=301, generator=lambda t: step, model=model, fix_feet=False)
    assert torch.equal(raw.trans[:, [0, 2]], walk.trans[:, [0, 2]])      # the clean-up moves no pelvis sideways
    rs = root_motion_stats(raw.joints())
    assert st["foot_skating_m_s"] < 0.15, st
    assert rs["floor_m"] <= st["floor_m"] + 1e-6 and rs["foot_skating_m_s"] > 3 * st["foot_skating_m_s"], rs


def test_plant_feet_keeps_the_supporting_foot_still():
    """Where the root path moves, the pelvis is carried by the foot that goes backwards (the supporting
    foot): that foot's world position does not change from one frame to the next, the pelvis travels
    forward, and the frames where the path is still are untouched."""
    from oohmg_lite.motion_features import VEL, from_features, to_features
    from oohmg_lite.skeleton import forward_kinematics
    c = data.resample(data.load_clip("walk"), 20.0)
    f = to_features(c.pose, c.trans, 20.0)
    path = torch.zeros(len(f), 3)
    path[5:20, 1] = 1.0
    g = t2m.plant_feet(f, path)
    moving = path[:, 1] > 0
    assert torch.equal(g[~moving], f[~moving]) and not torch.equal(g[moving, VEL], f[moving, VEL])
    assert float(g[moving, VEL.start + 1].mean()) > 0.3          # forward, about the walk's own speed
    pose, trans = from_features(g)
    feet = forward_kinematics(pose, trans)[:, [10, 11], :][:, :, [0, 2]]
    t = torch.arange(5, 19)
    slide = (feet[t + 1] - feet[t]).norm(dim=-1).min(-1).values   # the planted foot of each frame
    assert float(slide.max()) < 1e-4
    assert torch.equal(t2m.plant_feet(f, torch.zeros(len(f), 3)), f)
