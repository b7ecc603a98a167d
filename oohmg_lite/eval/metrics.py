"""The paper's evaluation metrics (supplementary Sec. 2.6), one function per metric.

    "As for text-to-pose generation, we mainly evaluate the CLIP similarity score (i.e., CLIP Score),
    in-distribution distance (i.e., In-distrib.), text-to-pose-to-text reconstruction loss (i.e. Cycle
    loss) and CLIP-R-precision (i.e., TopK)." -- "As for text-to-motion generation, we mainly evaluate the
    in-distribution degree (i.e., In-distrib.) and the extended CLIP-R-precision for motion (i.e., TopK)."
    -- and KP, "whether the generated motion contains [the condition] pose".

Text-to-pose (poses are ``(N, 24, 3)`` axis-angle, text features ``(N, D)`` unit vectors):

- :func:`teacher_score` -- the CLIP score: cosine of the text feature and the *original pipeline* feature
  of the generated pose (rendered, not TPA's estimate: a metric must not trust the network it trains on).
- :func:`in_distrib` -- the pose prior's reconstruction error (``prior.PosePrior.reconstruction_error``).
- :func:`cycle_loss` -- train an auxiliary regressor pose -> text feature, report its loss on held-out pairs.
- :func:`topk_r_precision` -- CLIP-R-precision: each text retrieves its own pose among all generated poses.

Text-to-motion (a motion is ``pose (T, 24, 3)`` with ``trans (T, 3)``, or just the pose):

- :func:`motion_in_distrib` -- the unconditioned motion VAE's reconstruction error (``motion.MotionVAE``).
- :func:`motion_topk` -- CLIP-R-precision extended to motions through their best-matching pose.
- :func:`kp` -- Eq. (1): mean over the K condition poses of the distance to the nearest frame.
- :func:`condition_pose_clusters` / :func:`sample_kp_conditions` -- the KP test set.

:func:`pose_metrics_table` / :func:`motion_metrics_table` / :func:`kp_table` run several methods through
all of them and time each (milliseconds per pose / per motion), for the notebooks.

Keys of the records, one word each across the kit (``metrics``, ``experiments``, ``text2pose.evaluate``):
``teacher_score`` (the paper's "CLIP score", measured with whichever teacher is loaded, so not always
CLIP; ``paper_clip_score`` is the paper's own number), ``in_distrib`` (metres for poses), ``top{K}`` (the
paper's TopK of generated poses among the texts). ``R@K`` (``train.recall_at``) is a different measurement:
retrieval between two sets of features (the teacher's report, TPA against the pipeline), so it keeps its
own name.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import OohmgError
from .retrieval import _poses, pipeline_features  # noqa: F401 (re-exported: notebook 05 calls it from here)
from ..rotations import axis_angle_to_rotation_6d
from ..prompts import kp_frames  # noqa: F401 (re-exported: where a KP prompt puts its poses)
from ..skeleton import NUM_BODY_JOINTS, NUM_JOINTS, forward_kinematics, root_relative_joints  # noqa: F401
from ..teacher import unit_features as _feats
from ..train import recall_at

DEFAULT_KS = (1, 5, 10)


# ---------------------------------------------------------------------------------------------- checks
def _ks(ks) -> tuple[int, ...]:
    ks = tuple(ks)
    if not ks or any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in ks):
        raise OohmgError(f"ks must be positive integers, got {ks}")
    return ks


def _text_features(texts, teacher, text_feats) -> torch.Tensor:
    if text_feats is not None:
        return _feats(text_feats, "text_feats", None if texts is None else len(texts))
    if teacher is None:
        raise OohmgError("give text_feats or a teacher to encode the texts")
    return _feats(teacher.encode_text(list(texts)), "teacher text features")


# ============================================================================================ text-to-pose
@dataclass
class TeacherScore:
    """``mean``: the CLIP score; ``per_item (N,)``: cos(text_i, pipeline(pose_i)); the features used."""
    mean: float
    per_item: torch.Tensor
    text_feats: torch.Tensor
    pose_feats: torch.Tensor


def teacher_score(texts, poses, teacher, text_feats: torch.Tensor | None = None,
                  pose_feats: torch.Tensor | None = None) -> TeacherScore:
    """The paper's **CLIP score**: "the CLIP similarity score" of a text and its generated pose.

    texts: ``list[str]`` (may be None when ``text_feats`` is given); poses: ``(N, 24, 3)``. The pose's
    feature is the teacher's *original pipeline* (renders; pass ``pose_feats`` to reuse computed ones),
    the text's the teacher's text encoder. Higher is better; a mismatched pair scores lower.
    """
    poses = _poses(poses)
    n = len(poses)
    if texts is not None and len(texts) != n:
        raise OohmgError(f"{len(texts)} texts but {n} poses: one pose per text")
    tf = _text_features(texts, teacher, text_feats)
    if len(tf) != n:
        raise OohmgError(f"{len(tf)} text features but {n} poses: one pose per text")
    pf = pipeline_features(poses, teacher) if pose_feats is None else _feats(pose_feats, "pose_feats", n)
    per = (tf * pf).sum(-1)
    return TeacherScore(float(per.mean()), per, tf, pf)


def in_distrib(poses, prior, space: str = "joints", reduction: str = "mean"):
    """The paper's **In-distrib.**: "the reconstruction loss of the VPoser. If the generated pose is similar
    to the training poses of VPoser, the reconstruction is likely to be small."

    ``(N, 24, 3)`` -> the prior's error of ``decode(mu(pose))`` (``space="joints"``: mean per-joint position
    error in metres; ``"rotation"``: rotation-matrix MSE). ``reduction="none"`` gives the ``(N,)`` errors.
    """
    if reduction not in ("mean", "none"):
        raise OohmgError(f"reduction must be 'mean' or 'none', got {reduction!r}")
    err = prior.reconstruction_error(_poses(poses)[:, 1:1 + NUM_BODY_JOINTS], space=space).float().cpu()
    return float(err.mean()) if reduction == "mean" else err


@dataclass
class CycleConfig:
    """The auxiliary regressor of the Cycle loss. The field defaults are the ``paper()`` preset: "The
    structure of the auxiliary regression model is similar to the pose encoder of TPA. The hidden size is
    512 and the number of ResBlock is 2, and no dropout. The learning rate is 1e-3 and the number of
    iterations is 1e4." ``lite()`` lists what it changes; ``quick()`` is for tests.

    The paper gives no batch size; 1024 is TPA's. AdamW without weight decay (= Adam) and CosineAnnealingLR,
    like every network of the paper (``train.fit``).
    """
    hidden: int = 512
    blocks: int = 2
    dropout: float = 0.0
    lr: float = 1e-3
    steps: int = 10_000
    batch_size: int = 1024
    val_fraction: float = 0.2   # pairs held out: the loss is reported on them (see cycle_loss)
    seed: int = 0

    @classmethod
    def paper(cls) -> "CycleConfig":
        return cls()

    @classmethod
    def lite(cls) -> "CycleConfig":
        """About 10 s on one CPU core for a few hundred texts."""
        return cls(hidden=256, steps=1000, batch_size=256)

    @classmethod
    def quick(cls) -> "CycleConfig":
        """A second or two: tests."""
        return dataclasses.replace(cls.lite(), hidden=64, steps=300, batch_size=128)


@dataclass
class CycleResult:
    """``loss``: held-out regression loss (the metric); ``train_loss``: on the training pairs; ``floor``:
    held-out loss of the best constant (the mean training feature), what poses carrying no text get;
    ``val_cos``: held-out mean cosine of prediction and text feature; ``n_train`` / ``n_val``; ``seconds``."""
    loss: float
    train_loss: float
    floor: float
    val_cos: float
    n_train: int
    n_val: int
    seconds: float


def cycle_loss(poses, text_feats: torch.Tensor, config: CycleConfig | None = None,
               progress: bool = False) -> CycleResult:
    """The paper's **Cycle loss**: "we train an auxiliary neural network for each method to learn the reverse
    mapping from the generated poses to their corresponding text features. And if the regression loss is
    smaller, the generated poses are more likely to carry more textual information and thus more diverse."

    poses ``(N, 24, 3)`` (their 21 body joints' 6D, ``(N, 126)``, are the input, as for TPA), text_feats
    ``(N, D)``. The loss is TPA's distillation loss, ``MSE + (1 - cos)`` (``tpa.distill_loss``), the
    regressor being "similar to the pose encoder of TPA".

    **Split.** The paper does not say on which pairs the loss is read. A training loss rewards a regressor
    that memorises N pairs, which any N distinct poses allow, even poses unrelated to their texts; so the
    kit holds out ``config.val_fraction`` of the pairs (a random permutation seeded by ``config.seed``) and
    reports the loss on them: only a pose -> text mapping that generalises scores low. The training loss
    and the constant-predictor ``floor`` are reported beside it.
    """
    from .. import train
    from ..nets import ResNetMLP
    from ..tpa import distill_loss

    config = config or CycleConfig.lite()
    poses = _poses(poses)
    n = len(poses)
    tf = _feats(text_feats, "text_feats", n)
    n_val = int(round(config.val_fraction * n))
    if not 0.0 < config.val_fraction < 1.0 or n_val < 1 or n - n_val < 2:
        raise OohmgError(f"cycle_loss needs at least one held-out and two training pairs: {n} pairs with "
                         f"val_fraction={config.val_fraction}")
    x = axis_angle_to_rotation_6d(poses[:, 1:1 + NUM_BODY_JOINTS]).reshape(n, -1)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(config.seed))
    tr, va = perm[n_val:], perm[:n_val]
    x_tr, y_tr, x_va, y_va = x[tr], tf[tr], x[va], tf[va]

    t0 = time.perf_counter()
    torch.manual_seed(config.seed)  # the regressor's initialisation
    net = ResNetMLP(x.shape[1], tf.shape[1], hidden=config.hidden, blocks=config.blocks, dropout=config.dropout)
    bs = min(config.batch_size, len(tr))

    def batch_fn(step, b, gen):
        i = torch.randint(len(tr), (b,), generator=gen)
        return x_tr[i], y_tr[i]

    train.fit(net, batch_fn, lambda m, b: distill_loss(m(b[0]), b[1]), steps=config.steps, lr=config.lr,
              batch_size=bs, seed=config.seed, progress=progress, log_every=max(1, config.steps // 10),
              desc="cycle regressor")
    net.eval()
    with torch.no_grad():
        pred_va, pred_tr = net(x_va), net(x_tr)
        floor = float(distill_loss(y_tr.mean(0, keepdim=True).expand_as(y_va), y_va))
        return CycleResult(loss=float(distill_loss(pred_va, y_va)), train_loss=float(distill_loss(pred_tr, y_tr)),
                           floor=floor, val_cos=float(F.cosine_similarity(pred_va, y_va, dim=-1).mean()),
                           n_train=len(tr), n_val=n_val, seconds=time.perf_counter() - t0)


def topk_r_precision(text_feats: torch.Tensor, pose_feats: torch.Tensor, ks: Sequence[int] = DEFAULT_KS) -> dict:
    """The paper's **TopK** for poses, CLIP-R-precision (Park et al. 2021) as the kit reads it: for each
    text, rank *all* N generated poses by the teacher's similarity (cosine of ``text_feats (N, D)`` and the
    poses' pipeline features ``pose_feats (N, D)``); a hit when the text's own pose (row i <-> pose i) is
    among the top K. Returns ``{"top1": ..., "top5": ..., ...}``, fractions in [0, 1]; chance is K / N.
    Ties are broken at random, in expectation (``train.recall_at``): identical poses score chance.
    (Park et al. rank one image's true caption among 99 random ones; with N texts in a test set, the kit
    uses all N, so TopK of different test-set sizes are not comparable.)"""
    ks = _ks(ks)
    tf = _feats(text_feats, "text_feats")
    pf = _feats(pose_feats, "pose_feats", len(tf))
    if tf.shape[1] != pf.shape[1]:
        raise OohmgError(f"text_feats ({tf.shape[1]}-d) and pose_feats ({pf.shape[1]}-d) differ in size")
    return recall_at(tf @ pf.T, ks, name="top")


# ========================================================================================== text-to-motion
def _motion_pose(m) -> torch.Tensor:
    """A motion (``pose (T, 24, 3)`` or ``(pose, trans)``) -> its pose tensor."""
    pose = m[0] if isinstance(m, (tuple, list)) else m
    if not isinstance(pose, torch.Tensor) or pose.dim() != 3 or pose.shape[1:] != (NUM_JOINTS, 3) or len(pose) == 0:
        raise OohmgError(f"a motion must be a (T, 24, 3) pose tensor or a (pose, trans) pair, got "
                         f"{tuple(pose.shape) if isinstance(pose, torch.Tensor) else type(pose).__name__}")
    return pose.detach().float().cpu()


def motion_in_distrib(motions, motion_vae, reduction: str = "mean"):
    """The paper's **In-distrib.** for motions: "reconstruction loss of a pretrained motion VAE [...] similar
    to the architecture of ACTOR without condition input" (``motion.MotionVAE.reconstruction_error``: mean
    per-joint position error in metres, without the integrated path: pose, root tilt and height count,
    where the pelvis travels does not).

    motions: a list of ``(pose (T, 24, 3), trans (T, 3))`` pairs, or ``(N, T, 136)`` motion features.
    A motion longer than the VAE's window is cut into equal consecutive chunks (features computed on the
    whole motion first), and its error is the frame-weighted mean over them. ``reduction="none"``: ``(N,)``.
    """
    from ..motion import NUM_FEATURES, to_features

    if reduction not in ("mean", "none"):
        raise OohmgError(f"reduction must be 'mean' or 'none', got {reduction!r}")
    fps, window = motion_vae.config.fps, motion_vae.config.window
    if isinstance(motions, torch.Tensor):
        if motions.dim() != 3 or motions.shape[-1] != NUM_FEATURES:
            raise OohmgError(f"motion features must have shape (N, T, {NUM_FEATURES}), got {tuple(motions.shape)}")
        feats = list(motions.float())
    else:
        if not isinstance(motions, (list, tuple)) or not motions:
            raise OohmgError("motions must be a non-empty list of (pose, trans) pairs or a features tensor")
        feats = []
        for i, m in enumerate(motions):
            if not (isinstance(m, (tuple, list)) and len(m) == 2):
                raise OohmgError(f"motions[{i}] must be a (pose (T, 24, 3), trans (T, 3)) pair")
            feats.append(to_features(_motion_pose(m), torch.as_tensor(m[1]).float().cpu(), fps))
    chunks, owner = [], []
    for i, f in enumerate(feats):
        parts = -(-len(f) // window)
        for c in torch.tensor_split(f, parts):
            chunks.append(c)
            owner.append(i)
    L = max(len(c) for c in chunks)
    x = torch.zeros(len(chunks), L, NUM_FEATURES)
    pad = torch.ones(len(chunks), L, dtype=torch.bool)
    for j, c in enumerate(chunks):
        x[j, :len(c)] = c
        pad[j, :len(c)] = False
    # Rows after a chunk's end hold zeros: give them the chunk's last frame so nothing odd is decoded there.
    for j, c in enumerate(chunks):
        x[j, len(c):] = c[-1]
    err = motion_vae.reconstruction_error(x.to(motion_vae.feat_mean), pad.to(motion_vae.feat_mean.device)).cpu()
    lens = torch.tensor([len(c) for c in chunks], dtype=err.dtype)
    own = torch.tensor(owner)
    per = torch.zeros(len(feats)).index_add_(0, own, err * lens) / torch.zeros(len(feats)).index_add_(0, own, lens)
    return float(per.mean()) if reduction == "mean" else per


def motion_pose_features(motions, encode: Callable[[torch.Tensor], torch.Tensor], stride: int = 1) -> list[torch.Tensor]:
    """The pose features of every ``stride``-th frame of each motion: ``[(T_i', D)]``.

    encode: ``(N, 24, 3) -> (N, D)``, e.g. ``teacher.original_pipeline`` (the paper's CLIP; renders) or
    ``tpa.encode_pose`` (fast). The root is set to identity first: a pose's feature is of the body, as in
    the pose bank and TPA (which reads no root), so the heading a motion has reached does not count.
    """
    if int(stride) < 1:
        raise OohmgError(f"stride must be >= 1, got {stride}")
    poses = [_motion_pose(m)[::int(stride)].clone() for m in motions]
    if not poses:
        raise OohmgError("motions is empty")
    flat = torch.cat(poses)
    flat[:, 0] = 0
    with torch.no_grad():
        f = _feats(encode(flat), "encoded motion poses")
    return list(torch.split(f, [len(p) for p in poses]))


def motion_topk(text_feats: torch.Tensor, motion_pose_feats: Sequence[torch.Tensor],
                ks: Sequence[int] = DEFAULT_KS) -> dict:
    """The paper's **TopK** for motions, "the extended CLIP-R-precision for motion": "the text-motion matching
    is accurate if, among all poses of the generated motion from different texts, the best-matched pose of
    the text is located in the generated motion of the text."

    text_feats ``(N, D)``; motion_pose_feats: N tensors ``(T_i, D)``, the poses of the motion generated for
    text i. The paper's definition is Top1; the kit extends it to K thus: a motion's score for a text is
    its best pose's cosine with the text; the motions are ranked by that score; a hit when the text's own
    motion is among the top K (Top1 is then exactly the paper's sentence). Ties as in
    :func:`topk_r_precision`. Returns ``{"top1": ..., ...}``.
    """
    ks = _ks(ks)
    tf = _feats(text_feats, "text_feats")
    if len(motion_pose_feats) != len(tf):
        raise OohmgError(f"{len(tf)} texts but {len(motion_pose_feats)} motions: one motion per text")
    best = torch.stack([(tf @ _feats(m, f"motion_pose_feats[{i}]").T).max(1).values
                        for i, m in enumerate(motion_pose_feats)], 1)  # (texts, motions)
    return recall_at(best, ks, name="top")


def pose_distances(a: torch.Tensor, b: torch.Tensor, space: str = "joints") -> torch.Tensor:
    """``(K, 24, 3)`` x ``(T, 24, 3)`` axis-angle -> ``(K, T)`` distances.

    ``space="joints"`` (default): mean per-joint position error in metres of the root-relative joints
    (:func:`root_relative_joints`: root rotation and translation do not count; the condition poses of KP
    are root-less cluster poses). ``space="rotation"``: Eq. (1) read literally, the Euclidean norm of the
    difference of the poses' vectors, a pose being its 21 body joints' 6D rotations (126 numbers).
    """
    if space == "joints":
        ja, jb = root_relative_joints(a), root_relative_joints(b)
        return (ja[:, None] - jb[None]).norm(dim=-1).mean(-1)
    if space == "rotation":
        va = axis_angle_to_rotation_6d(a[:, 1:1 + NUM_BODY_JOINTS]).flatten(1)
        vb = axis_angle_to_rotation_6d(b[:, 1:1 + NUM_BODY_JOINTS]).flatten(1)
        return torch.cdist(va[None].double(), vb[None].double())[0].float()
    raise OohmgError(f"space must be 'joints' or 'rotation', got {space!r}")


def kp_joints(motion_joints: torch.Tensor, condition_joints: torch.Tensor) -> float:
    """Eq. (1) on joint positions given directly: ``(T, J, 3)`` motion, ``(K, J, 3)`` conditions ->
    ``1/K sum_k min_t MPJPE(p'_k, p_t)`` (same units as the input)."""
    if motion_joints.dim() != 3 or condition_joints.dim() != 3 or motion_joints.shape[1:] != condition_joints.shape[1:]:
        raise OohmgError(f"kp_joints needs (T, J, 3) and (K, J, 3) joints, got {tuple(motion_joints.shape)} "
                         f"and {tuple(condition_joints.shape)}")
    d = (condition_joints[:, None] - motion_joints[None]).norm(dim=-1).mean(-1)
    return float(d.min(1).values.mean())


def kp(motion, condition_poses, space: str = "joints") -> float:
    """The paper's **KP**, supplementary Eq. (1):

        KP(m, {p'_k}) = 1/K sum_{k=1..K} min_{p_j in m} || p'_k - p_j ||_2

    "The smaller the reconstruction error is, the better the generated motion preserves the conditional
    poses." motion: ``(T, 24, 3)`` (or ``(pose, trans)``); condition_poses: ``(K, 24, 3)``. Distances by
    :func:`pose_distances` (default: root-relative joints, metres per joint).
    """
    m = _motion_pose(motion)
    c = _poses(condition_poses, "condition_poses")
    return float(pose_distances(c, m, space).min(1).values.mean())


def condition_pose_clusters(n_clusters: int = 256, seed: int = 0, poses: torch.Tensor | None = None,
                            iters: int = 50) -> torch.Tensor:
    """The KP condition poses: "We use the 4096 clustered poses used in AvatarCLIP as the condition poses."

    AvatarCLIP's 4096 come from AMASS, which the kit cannot ship; it clusters its own mocap instead: every
    frame of the shipped clips and their mirrors (``data.mocap_poses(fps=20)``, ~1400 poses, root at
    identity) by k-means (k-means++ start, Lloyd iterations, seeded) on root-relative joint positions, the
    space KP measures in. 256 clusters keep ~5 frames per cluster (4096 of AMASS's millions is far
    coarser still). Each cluster is represented by its member closest to the centre, so every condition
    pose is a real pose. Returns ``(n_clusters, 24, 3)``, sorted by cluster size (largest first).
    """
    from .. import data

    poses = data.mocap_poses(fps=20) if poses is None else _poses(poses)
    if isinstance(n_clusters, bool) or not isinstance(n_clusters, int) or not 1 <= n_clusters <= len(poses):
        raise OohmgError(f"n_clusters must be an integer in [1, {len(poses)}] (the number of poses), got {n_clusters!r}")
    x = root_relative_joints(poses).flatten(1).double()
    g = torch.Generator().manual_seed(seed)
    # k-means++ (Arthur & Vassilvitskii 2007): each new centre drawn with probability ~ squared distance.
    centres = [x[torch.randint(len(x), (1,), generator=g)]]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for _ in range(1, n_clusters):
        i = torch.multinomial(d2.clamp(min=0) + 1e-18, 1, generator=g)
        centres.append(x[i])
        d2 = torch.minimum(d2, ((x - x[i]) ** 2).sum(1))
    c = torch.cat(centres)
    for _ in range(iters):
        assign = torch.cdist(x, c).argmin(1)
        new = torch.zeros_like(c).index_add_(0, assign, x)
        count = torch.bincount(assign, minlength=n_clusters)
        new = torch.where(count[:, None] > 0, new / count.clamp(min=1)[:, None], c)  # an empty cluster keeps its centre
        if torch.equal(new, c):
            break
        c = new
    assign = torch.cdist(x, c).argmin(1)
    dist = torch.cdist(c, x)
    dist[assign[None].expand_as(dist) != torch.arange(n_clusters)[:, None]] = float("inf")
    rep = dist.argmin(1)  # an empty cluster (never seen in practice) falls back to the nearest pose overall
    empty = torch.bincount(assign, minlength=n_clusters) == 0
    rep[empty] = torch.cdist(c[empty], x).argmin(1)
    order = torch.argsort(-torch.bincount(assign, minlength=n_clusters), stable=True)
    return poses[rep[order]].clone()


def sample_kp_conditions(K: int, n: int, seed: int = 0, clusters: torch.Tensor | None = None) -> torch.Tensor:
    """The KP test set: "We randomly sample from the clustered poses to construct the KP test set, where
    K in {1, 2, 3} indicates the number of the condition poses used for generation a motion."

    ``(n, K, 24, 3)``: n cases of K distinct cluster poses each (default clusters:
    :func:`condition_pose_clusters`), drawn with a generator seeded by ``seed``.
    """
    clusters = condition_pose_clusters() if clusters is None else _poses(clusters, "clusters")
    if isinstance(K, bool) or not isinstance(K, int) or not 1 <= K <= len(clusters):
        raise OohmgError(f"K must be an integer in [1, {len(clusters)}], got {K!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise OohmgError(f"n must be a positive integer, got {n!r}")
    g = torch.Generator().manual_seed(seed)
    idx = torch.stack([torch.randperm(len(clusters), generator=g)[:K] for _ in range(n)])
    return clusters[idx]


# ================================================================================================ tables
def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def pose_metrics(poses, texts, teacher, prior=None, text_feats: torch.Tensor | None = None,
                 ks: Sequence[int] = DEFAULT_KS, cycle: CycleConfig | None | bool = None) -> dict:
    """Every text-to-pose metric of ``poses (N, 24, 3)`` generated for ``texts``: ``teacher_score``,
    ``in_distrib`` (with a prior), ``cycle_loss`` / ``cycle_floor`` (unless ``cycle=False``; default
    ``CycleConfig.lite()``), ``top{K}``. Renders each pose once (the original pipeline)."""
    s = teacher_score(texts, poses, teacher, text_feats)
    out = {"teacher_score": s.mean}
    if prior is not None:
        out["in_distrib"] = in_distrib(poses, prior)
    if cycle is not False:
        c = cycle_loss(poses, s.text_feats, None if cycle in (None, True) else cycle)
        out["cycle_loss"], out["cycle_floor"] = c.loss, c.floor
    out.update(topk_r_precision(s.text_feats, s.pose_feats, ks))
    return out


def pose_metrics_table(methods: dict[str, Callable[[list[str]], torch.Tensor]], texts: list[str], teacher,
                       prior=None, ks: Sequence[int] = DEFAULT_KS, cycle: CycleConfig | None | bool = None) -> dict:
    """``{name: generate(texts) -> (N, 24, 3)}`` -> ``{name: {metric: value, "ms_per_pose": ...}}``.

    The time is the wall time of ``generate`` alone over all N texts, divided by N."""
    if not methods:
        raise OohmgError("methods is empty: give {name: generate}")
    tf = _text_features(texts, teacher, None)
    table = {}
    for name, gen in methods.items():
        poses, sec = _timed(gen, list(texts))
        poses = _poses(poses, f"{name}'s poses")
        if len(poses) != len(texts):
            raise OohmgError(f"{name} returned {len(poses)} poses for {len(texts)} texts")
        row = pose_metrics(poses, texts, teacher, prior, tf, ks, cycle)
        row["ms_per_pose"] = 1000 * sec / len(texts)
        table[name] = row
    return table


def motion_metrics(motions, texts, encode, motion_vae=None, text_feats: torch.Tensor | None = None,
                   teacher=None, ks: Sequence[int] = DEFAULT_KS, stride: int = 1) -> dict:
    """Every text-to-motion metric of ``motions`` (one ``(pose, trans)`` per text): ``in_distrib`` (with a
    motion VAE) and ``top{K}`` with pose features from ``encode`` (see :func:`motion_pose_features`)."""
    tf = _text_features(texts, teacher, text_feats)
    out = {}
    if motion_vae is not None:
        out["in_distrib"] = motion_in_distrib(motions, motion_vae)
    out.update(motion_topk(tf, motion_pose_features(motions, encode, stride), ks))
    return out


def motion_metrics_table(methods: dict[str, Callable[[list[str], int], list]], texts: list[str], T: int,
                         encode, teacher, motion_vae=None, ks: Sequence[int] = DEFAULT_KS, stride: int = 1) -> dict:
    """``{name: generate_motions(texts, T) -> [(pose, trans)]}`` -> ``{name: {metric: value,
    "ms_per_motion": ...}}``; text features from ``teacher``."""
    if not methods:
        raise OohmgError("methods is empty: give {name: generate_motions}")
    tf = _text_features(texts, teacher, None)
    table = {}
    for name, gen in methods.items():
        motions, sec = _timed(gen, list(texts), T)
        if len(motions) != len(texts):
            raise OohmgError(f"{name} returned {len(motions)} motions for {len(texts)} texts")
        row = motion_metrics(motions, texts, encode, motion_vae, tf, ks=ks, stride=stride)
        row["ms_per_motion"] = 1000 * sec / len(texts)
        table[name] = row
    return table


def kp_cases(methods: dict[str, Callable[[torch.Tensor, int], object]], T: int = 60, Ks: Sequence[int] = (1, 2, 3),
             n: int = 20, seed: int = 0, clusters: torch.Tensor | None = None, space: str = "joints") -> dict:
    """``{name: complete(condition_poses (K, 24, 3), T) -> motion}`` -> ``{name: {"kp": {K: (n,) float64
    array of KP (metres), one per case}, "ms_per_motion": ...}}``: each method gets the same n cases per K
    (poses to be placed at :func:`kp_frames`, which is the method's business); every case kept, for
    intervals. ``ms_per_motion`` times ``complete`` alone."""
    clusters = condition_pose_clusters(seed=seed) if clusters is None else clusters
    cases = {K: sample_kp_conditions(K, n, seed + K, clusters) for K in Ks}
    out = {}
    for name, complete in methods.items():
        per_k, total, count = {}, 0.0, 0
        for K, conds in cases.items():
            vals = []
            for c in conds:
                m, sec = _timed(complete, c, T)
                total, count = total + sec, count + 1
                vals.append(kp(m, c, space))
            per_k[K] = np.array(vals, dtype=np.float64)
        out[name] = {"kp": per_k, "ms_per_motion": 1000 * total / count}
    return out


def kp_table(methods: dict[str, Callable[[torch.Tensor, int], object]], T: int = 60, Ks: Sequence[int] = (1, 2, 3),
             n: int = 20, seed: int = 0, clusters: torch.Tensor | None = None, space: str = "joints") -> dict:
    """:func:`kp_cases` as means: ``{name: {"kp1": ..., "kp2": ..., "kp3": ..., "ms_per_motion": ...}}``."""
    return {name: {**{f"kp{K}": sum(v.tolist()) / len(v) for K, v in r["kp"].items()},
                   "ms_per_motion": r["ms_per_motion"]}
            for name, r in kp_cases(methods, T, Ks, n, seed, clusters, space).items()}

