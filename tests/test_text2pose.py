"""Text-to-pose: noise features (Eq. 5), L_TPA and the Score loss, the L2 term, training, shipped generator."""
import dataclasses
import math

import pytest
import torch
import torch.nn.functional as F

from oohmg_lite import text2pose as t2p
from oohmg_lite.assets import read_manifest
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import full_pose

# Measured with the shipped wordless generator (its manifest entry has the report); margins below.
SHIPPED_MIN_CONCEPT_ACC = 0.8  # measured 0.9615 (25 of 26 prompts: 26 with the pull alone, 0.8462 before it); chance 0.043


def _shipped(*names):
    files = read_manifest()["files"]
    missing = [n for n in names if n not in files]
    if missing:
        pytest.skip(f"shipped asset(s) not built yet: {missing}")


# ---------------------------------------------------------------------------------------------- noise
def test_noise_features_are_half_normal_half_uniform_with_a_bias():
    g = torch.Generator().manual_seed(0)
    f, raw, bias, is_normal = t2p.noise_features(4001, 256, g, return_raw=True)
    assert f.shape == (4001, 256) and int(is_normal.sum()) == 2000
    assert torch.allclose(f.norm(dim=-1), torch.ones(4001), atol=1e-5)
    normal, uniform = raw[is_normal], raw[~is_normal]
    assert float(normal.mean()) == pytest.approx(0.0, abs=0.01)
    assert float(normal.std()) == pytest.approx(1.0, abs=0.01)
    assert float(normal.abs().max()) > 3.5                        # tails a uniform cannot have
    kurt = float(((normal - normal.mean()) ** 4).mean() / normal.var() ** 2)
    assert kurt == pytest.approx(3.0, abs=0.05)                   # Gaussian
    assert float(uniform.abs().max()) <= 1.0
    assert float(uniform.var()) == pytest.approx(1 / 3, abs=0.01)
    kurt_u = float(((uniform - uniform.mean()) ** 4).mean() / uniform.var() ** 2)
    assert kurt_u == pytest.approx(1.8, abs=0.05)                 # uniform
    assert bias.shape == (4001, 1) and float(bias.abs().max()) <= 1.0
    assert float(bias.var()) == pytest.approx(1 / 3, abs=0.03)
    # the bias is one scalar per row, subtracted before normalising (the fragment's sign)
    assert torch.allclose(f, F.normalize(raw - bias, dim=-1))
    # both kinds appear in any slice of the batch (a DDP rank's)
    assert 0.3 < float(is_normal[:500].float().mean()) < 0.7


def test_noise_features_are_deterministic_and_checked():
    a = t2p.noise_features(8, 4, torch.Generator().manual_seed(5))
    b = t2p.noise_features(8, 4, torch.Generator().manual_seed(5))
    assert torch.equal(a, b)
    with pytest.raises(OohmgError):
        t2p.noise_features(0, 4)


# ---------------------------------------------------------------------------------------------- losses
def test_tpa_loss_hand_computed():
    pose = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    text = torch.tensor([[1.0, 0.0], [0.6, 0.8]])
    # s = [[1, .6], [0, .8]] / 0.05 = [[20, 12], [0, 16]]
    rows = (20 - math.log(math.exp(20) + math.exp(12)) + 16 - math.log(math.exp(0) + math.exp(16))) / 2
    cols = (20 - math.log(math.exp(20) + math.exp(0)) + 16 - math.log(math.exp(12) + math.exp(16))) / 2
    expected = -(rows + cols) / 2
    assert float(t2p.tpa_loss(pose, text, 0.05)) == pytest.approx(expected, rel=1e-5)
    assert float(t2p.tpa_loss(3 * pose, text, 0.05)) == pytest.approx(expected, rel=1e-5)  # normalised inside


def test_tpa_loss_is_symmetric_and_prefers_matched_pairs():
    g = torch.Generator().manual_seed(1)
    a = F.normalize(torch.randn(32, 16, generator=g), dim=-1)
    b = F.normalize(a + 0.3 * torch.randn(32, 16, generator=g), dim=-1)
    assert float(t2p.tpa_loss(a, b)) == pytest.approx(float(t2p.tpa_loss(b, a)), rel=1e-6)
    matched = float(t2p.tpa_loss(a, b))
    shuffled = float(t2p.tpa_loss(a, b[torch.randperm(32, generator=g)]))
    assert matched < 0.5 * shuffled
    assert shuffled > 0.5 * math.log(32)  # near chance, log N, for unrelated pairs


def test_score_loss_is_minus_the_mean_cosine():
    a = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    b = torch.tensor([[1.0, 1.0], [0.0, -1.0]])
    assert float(t2p.score_loss(a, b)) == pytest.approx(-(math.sqrt(0.5) - 1) / 2, rel=1e-6)


def test_lambda_l2_adds_the_mean_squared_latent():
    from oohmg_lite.prior import PosePrior, PriorConfig
    from oohmg_lite.tpa import TPA, TPAConfig

    torch.manual_seed(0)
    prior = PosePrior(PriorConfig.quick()).eval().requires_grad_(False)
    tpa = TPA(16, TPAConfig.quick()).eval().requires_grad_(False)
    gen = t2p.TextToPose(16, t2p.Text2PoseConfig.quick()).eval()
    f = t2p.noise_features(8, 16, torch.Generator().manual_seed(0))
    z = gen(f)
    cfg0 = t2p.Text2PoseConfig.quick()
    cfg0.lambda_l2 = 0.0
    cfg1 = t2p.Text2PoseConfig.quick()
    cfg1.lambda_l2 = 0.5
    l0, logs0 = t2p.t2p_loss(gen, f, prior, tpa, cfg0)
    l1, _ = t2p.t2p_loss(gen, f, prior, tpa, cfg1)
    assert float(l1.detach() - l0.detach()) == pytest.approx(0.5 * float((z.detach() ** 2).mean()), rel=1e-4)
    assert float(l0.detach()) == pytest.approx(float(logs0["align"]), rel=1e-6)
    # gradients reach the generator through the frozen prior decoder and TPA, and only the generator
    l1.backward()
    assert all(p.grad is not None for p in gen.parameters())
    assert all(p.grad is None for p in list(prior.parameters()) + list(tpa.parameters()))


def _tiny_parts():
    from oohmg_lite.prior import PosePrior, PriorConfig
    from oohmg_lite.tpa import TPA, TPAConfig
    torch.manual_seed(0)
    return (PosePrior(PriorConfig.quick()).eval().requires_grad_(False),
            TPA(16, TPAConfig.quick()).eval().requires_grad_(False))


def test_proposals_the_winner_is_the_best_objective_and_only_winners_learn_without_epsilon():
    prior, tpa = _tiny_parts()
    cfg = t2p.Text2PoseConfig.quick()
    cfg.heads, cfg.wta_epsilon, cfg.lambda_l2 = 4, 0.0, 0.1
    gen = t2p.TextToPose(16, cfg, prior=prior, tpa=tpa)
    f = t2p.noise_features(6, 16, torch.Generator().manual_seed(0))
    gen.eval()
    z = gen(f)
    assert z.shape == (6, 4, cfg.latent_dim)
    obj, pf = t2p.proposal_objective(z.detach(), f, prior, tpa, cfg.lambda_l2)
    by_hand = F.cosine_similarity(tpa.encode_pose(prior.decode_matrot(z[2, 3:4].detach())), f[2:3]) \
        - 0.1 * (z[2, 3].detach() ** 2).mean()
    assert float(obj[2, 3]) == pytest.approx(float(by_hand), abs=1e-5)
    win = obj.argmax(1)
    assert torch.allclose(gen.latent(f, refine_steps=0), z.detach()[torch.arange(6), win], atol=1e-6)  # the winner
    assert len(set(win.tolist())) > 1                                          # different starts win
    loss, _ = t2p.t2p_loss(gen, f, prior, tpa, cfg)
    loss.backward()
    rows = gen.net.out.weight.grad.view(4, cfg.latent_dim, -1).abs().sum((1, 2))
    lost = [k for k in range(4) if k not in win.tolist()]
    assert lost and all(float(rows[k]) == 0 for k in lost)                     # epsilon 0: losers get nothing
    assert all(float(rows[k]) > 0 for k in set(win.tolist()))
    gen.zero_grad()
    cfg.wta_epsilon = 0.05
    t2p.t2p_loss(gen, f, prior, tpa, cfg)[0].backward()
    assert all(float(r) > 0 for r in gen.net.out.weight.grad.view(4, cfg.latent_dim, -1).abs().sum((1, 2)))


def test_one_proposal_is_the_papers_generator():
    prior, tpa = _tiny_parts()
    cfg = t2p.Text2PoseConfig.quick()
    gen = t2p.TextToPose(16, cfg, prior=prior, tpa=tpa).eval()
    f = t2p.noise_features(5, 16, torch.Generator().manual_seed(1))
    assert gen(f).shape == (5, cfg.latent_dim) and torch.allclose(gen.latent(f, refine_steps=0), gen(f), atol=1e-6)
    cfg.heads = 0
    with pytest.raises(OohmgError, match="heads"):
        cfg.check()


def test_refinement_climbs_the_objective_that_chose_the_answer_and_touches_nothing_else():
    """``refine_steps``: Adam on the answer's latent alone, per text (a text's answer does not depend on its
    batch), inside no_grad and inference_mode too; 0 is the network's own answer."""
    prior, tpa = _tiny_parts()
    tpa.requires_grad_(True), prior.requires_grad_(True)   # were anything but z to get gradients, these would
    cfg = dataclasses.replace(t2p.Text2PoseConfig.quick(), heads=4)
    assert cfg.refine_steps == t2p.Text2PoseConfig.lite().refine_steps == 5
    assert t2p.Text2PoseConfig.paper().refine_steps == t2p.Text2PoseConfig.lite_without_pull().refine_steps == 0
    gen = t2p.TextToPose(16, cfg, prior=prior, tpa=tpa).eval()
    f = t2p.noise_features(8, 16, torch.Generator().manual_seed(2))

    @torch.no_grad()
    def objective(z):
        return t2p.proposal_objective(z[:, None], f, prior, tpa, cfg.lambda_l2)[0][:, 0]

    z0, z5 = gen.latent(f, refine_steps=0), gen.latent(f)
    assert float((z5 - z0).norm(dim=-1).min()) > 0.05                       # every answer moved
    assert bool((objective(z5) > objective(z0) + 0.005).all()), (objective(z0), objective(z5))
    assert float(objective(gen.latent(f, refine_steps=20)).mean()) > float(objective(z5).mean())
    assert all(p.grad is None for p in [*tpa.parameters(), *prior.parameters(), *gen.parameters()])
    assert torch.allclose(gen.latent(f[3:5]), z5[3:5], atol=1e-5)            # batch-independent
    with torch.inference_mode():
        assert torch.equal(gen.latent(f), z5)
    assert torch.equal(gen.refine(z0, f, 0), z0)
    for bad in (-1, 1.5, True):
        with pytest.raises(OohmgError, match="refine_steps"):
            gen.latent(f, refine_steps=bad)
    for over in ({"refine_steps": -2}, {"refine_steps": 2.0}, {"refine_lr": 0.0}, {"refine_lr": float("nan")}):
        with pytest.raises(OohmgError, match="refine"):
            dataclasses.replace(cfg, **over).check()
    with torch.no_grad():
        assert torch.allclose(gen.generate(f), full_pose(prior.decode_axis_angle(z5)), atol=1e-6)
    one = t2p.TextToPose(16, dataclasses.replace(cfg, heads=1), prior=prior, tpa=tpa).eval()   # the paper's one head
    assert bool((objective(one.latent(f)) > objective(one.latent(f, refine_steps=0))).all())
    wide = one.double()   # another dtype than the prior's and TPA's: refined on theirs, returned in its own
    assert wide.latent(f.double()).dtype == torch.float64
    bare = t2p.TextToPose(16, dataclasses.replace(cfg, heads=1))
    with pytest.raises(OohmgError, match="prior and TPA"):
        bare.latent(f)
    assert bare.latent(f, refine_steps=0).shape == (8, cfg.latent_dim)


def test_a_generator_file_from_before_the_refinement_answers_unrefined(tmp_path):
    """A weights file whose config has no ``refine_steps`` (saved before the option) loads with 0, the answer it
    gave then; one with a broken setting is refused by name."""
    _shipped("tpa/tpa_lite.pt", "prior/vposer_lite.pt")
    from oohmg_lite import train
    model = t2p.train_text2pose(quick=True, progress=False, evaluate=False)
    cfg = {k: v for k, v in dataclasses.asdict(model.config).items() if k not in ("refine_steps", "refine_lr")}
    train.save_weights(model, tmp_path / "old.pt", {**cfg, "dim": model.dim})
    old = t2p.load_text2pose(tmp_path / "old.pt")
    texts = ["arms up", "a deep squat"]
    assert old.config.refine_steps == 0 and torch.equal(old.latent(texts), model.latent(texts, refine_steps=0))
    train.save_weights(model, tmp_path / "bad.pt", {**cfg, "dim": model.dim, "refine_lr": -1.0})
    with pytest.raises(OohmgError, match="bad.pt: its config is invalid.*refine_lr"):
        t2p.load_text2pose(tmp_path / "bad.pt")


def test_config_is_checked():
    with pytest.raises(OohmgError, match="mode"):
        t2p.train_text2pose(quick=True, mode="words")
    with pytest.raises(OohmgError, match="loss"):
        t2p.train_text2pose(quick=True, loss="mse")
    with pytest.raises(OohmgError, match="unknown text2pose config"):
        t2p.train_text2pose("huge")


# ---------------------------------------------------------------------------------------------- training
@pytest.mark.parametrize("loss", ["tpa", "score"])
def test_quick_wordless_training_loss_falls(loss):
    _shipped("tpa/tpa_lite.pt", "prior/vposer_lite.pt")
    model = t2p.train_text2pose(quick=True, loss=loss, progress=False, evaluate=False)
    h = model.history
    assert h["loss"][-1] < h["loss"][0] - (0.3 if loss == "tpa" else 0.05)
    assert h["score"][-1] > h["score"][0] + 0.05
    assert not any(p.requires_grad for p in model.parameters())


# ---------------------------------------------------------------------------------------------- shipped
def test_shipped_generator_is_deterministic_and_checks_input():
    _shipped("text2pose/t2p_wordless_lite.pt", "tpa/tpa_lite.pt", "prior/vposer_lite.pt", "teacher/mini.pt")
    model = t2p.load_text2pose()
    texts = ["a person with both arms raised above the head", "sitting on a chair"]
    a, b = model.generate(texts), model.generate(texts)
    assert a.shape == (2, 24, 3) and torch.equal(a, b)
    assert float(a[:, [0, 22, 23]].abs().max()) == 0.0
    f = model.features(texts)
    assert torch.allclose(model.generate(f), a, atol=1e-5)  # features re-normalised: last-bit differences
    with pytest.raises(OohmgError):
        model.generate(torch.zeros(2, model.dim + 1))
    with pytest.raises(OohmgError):
        model.generate([])


def test_shipped_generator_raises_the_arms_when_asked():
    _shipped("text2pose/t2p_wordless_lite.pt", "tpa/tpa_lite.pt", "prior/vposer_lite.pt", "teacher/mini.pt")
    from oohmg_lite.skeleton import JOINT_INDEX as J, forward_kinematics

    model = t2p.load_text2pose()
    up, down = forward_kinematics(model.generate(["arms raised above the head",
                                                  "standing still with arms relaxed"]))
    for side in ("left_wrist", "right_wrist"):
        assert float(up[J[side], 1] - up[J["head"], 1]) > 0.0      # hands above the head
        assert float(down[J[side], 1] - down[J["head"], 1]) < 0.0  # and not when not asked


def test_shipped_generator_concept_accuracy():
    _shipped("text2pose/t2p_wordless_lite.pt", "tpa/tpa_lite.pt", "prior/vposer_lite.pt", "teacher/mini.pt")
    model = t2p.load_text2pose()
    r = t2p.evaluate_generator(model)
    assert r["concept_acc"] >= SHIPPED_MIN_CONCEPT_ACC
    assert r["tpa_score"] > r["tpa_score_shuffled"] + 0.05
    assert r["concept_acc"] == pytest.approx(model.report["concept_acc"], abs=1e-6)


def test_quick_text_mode_trains_on_the_given_texts(tmp_path):
    _shipped("tpa/tpa_lite.pt", "prior/vposer_lite.pt", "teacher/mini.pt")
    texts = [t for t in t2p.CONCEPT_PROMPTS.values()]
    model = t2p.train_text2pose(quick=True, mode="random+text", texts=texts, progress=False, evaluate=False,
                                cache_dir=tmp_path)
    assert model.report["texts"] == len(texts) and len(list(tmp_path.glob("texts_*.pt"))) == 1
    assert model.config.matching_pull == 0         # the pull is the wordless mode's (lite and quick set 3)
    assert model.history["loss"][-1] < model.history["loss"][0]


def test_quick_training_with_proposals_saves_loads_and_beats_one_proposal(tmp_path):
    """The lite preset's proposals, at quick size: the file keeps ``heads``, the loaded generator answers one
    latent per text (the best of its K), and its winners score higher by TPA than one head trained alike."""
    import dataclasses
    _shipped("tpa/tpa_lite.pt", "prior/vposer_lite.pt")
    assert t2p.Text2PoseConfig.lite().heads == 8 and t2p.Text2PoseConfig.paper().heads == 1
    cfg = dataclasses.replace(t2p.Text2PoseConfig.quick(), heads=4)
    model = t2p.train_text2pose(cfg, out=tmp_path / "g.pt", progress=False, evaluate=False)
    one = t2p.train_text2pose(quick=True, progress=False, evaluate=False)
    back = t2p.load_text2pose(tmp_path / "g.pt")
    assert back.config.heads == 4 and back.config.refine_steps == cfg.refine_steps == 5
    texts = list(t2p.CONCEPT_PROMPTS.values())
    z = back.latent(texts)
    assert z.shape == (len(texts), cfg.latent_dim) and torch.equal(z, model.latent(texts))
    f = back.features(texts)
    score = {name: float((back.tpa.encode_pose(g.generate(f)) * f).sum(-1).mean()) for name, g in
             (("four", back), ("one", one))}
    assert score["four"] > score["one"] + 0.02, score


def test_shipped_generator_was_trained_against_the_shipped_tpa_and_prior():
    """A retrained TPA or prior makes the generator stale: retrain it (``train text2pose``)."""
    _shipped("text2pose/t2p_wordless_lite.pt", "tpa/tpa_lite.pt", "prior/vposer_lite.pt")
    files = read_manifest()["files"]
    entry = files["text2pose/t2p_wordless_lite.pt"]
    assert entry["tpa_sha256"] == files["tpa/tpa_lite.pt"]["sha256"]
    assert entry["prior_sha256"] == files["prior/vposer_lite.pt"]["sha256"]


# ---------------------------------------------------------------------------------------------- Matching pull
def test_matching_pull_is_checked():
    import dataclasses
    assert t2p.Text2PoseConfig.paper().matching_pull == 0 and t2p.Text2PoseConfig.lite().matching_pull == 3
    for bad in (-0.5, float("nan"), float("inf"), None):
        with pytest.raises(OohmgError, match="matching_pull"):
            dataclasses.replace(t2p.Text2PoseConfig.quick(), matching_pull=bad).check()


def test_matching_targets_are_matchings_answers_and_refuse_another_teachers_bank():
    _shipped("prior/vposer_lite.pt", "teacher/mini.pt")
    from oohmg_lite.eval.baselines import Matching
    from oohmg_lite.prior import load_prior
    from oohmg_lite.skeleton import body_pose
    from oohmg_lite.teacher import Bank, load_bank, load_teacher

    bank, prior = load_bank(), load_prior()
    m = t2p.MatchingTargets(bank, prior, bank.features.shape[1])
    f = t2p.noise_features(64, bank.features.shape[1], torch.Generator().manual_seed(3))
    idx, _ = Matching(load_teacher("mini"), bank).match(f)
    want = prior.encode(body_pose(bank.poses[idx[:, 0]])).mean
    assert torch.allclose(m.for_features(f), want, atol=1e-5)
    assert len(set(idx[:, 0].tolist())) > 20          # noise reaches many bank poses, not one
    small = Bank(bank.poses[:4], torch.randn(4, 16), bank.labels[:4], "other")
    with pytest.raises(OohmgError, match="bank encoded by TPA's teacher"):
        t2p.MatchingTargets(small, prior, bank.features.shape[1])


def test_matching_pull_brings_the_generator_to_matchings_answers():
    """Quick runs with and without the pull: with it, the generator's latents for fresh noise lie nearer the
    prior's codes of Matching's answers (what the pull teaches), and the loss logs the pull."""
    import dataclasses
    _shipped("tpa/tpa_lite.pt", "prior/vposer_lite.pt", "teacher/mini.pt")
    from oohmg_lite.teacher import load_bank

    dist = {}
    for pull in (0.0, 4.0):
        cfg = dataclasses.replace(t2p.Text2PoseConfig.quick(), matching_pull=pull)
        g = t2p.train_text2pose(cfg, progress=False, evaluate=False)
        assert ("pull" in g.history) == (pull > 0)
        m = t2p.MatchingTargets(load_bank(), g.prior, g.dim)
        f = t2p.noise_features(512, g.dim, torch.Generator().manual_seed(11))
        dist[pull] = float(((g.latent(f) - m.for_features(f)) ** 2).mean())
    assert dist[4.0] < 0.8 * dist[0.0], dist  # measured 0.54 against 0.81 (120 quick steps)
