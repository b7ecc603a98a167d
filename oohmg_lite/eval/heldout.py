"""The held-out paraphrase suite: how the kit does on a user's words.

Free-form texts for the 26 concepts of ``posecodes.CONCEPTS``, written without the captioner in view
(``assets/texts/paraphrases.jsonl``, 56 texts, and ``assets/texts/paraphrases_heldout.jsonl``, 104 more
written later and never used to choose anything). Every method's pose for a text is judged
*geometrically* (``retrieval.shown_concepts``: does the pose show the concept?), never by the teacher that
trained it; beside each count stand its 95 % Wilson interval and chance (a random pose of the prior).
Also reported: the teacher's score of the output through the original (pyrender) pipeline, how far TPA's
feature of the output agrees with that pipeline (where TPA is fooled, the generator's poses score high by
TPA and low by the pipeline), and left/right swaps (the mirror concept shown instead of the asked one).
Every method is also compared with Matching *text by text* (``paired``: the same texts, so the difference
has a narrower interval than the two counts' own): the difference in hits with its paired bootstrap 95 %
interval and McNemar's exact p, and the same for the pipeline score.

``python -m oohmg_lite experiment paraphrases --json FILE`` runs it.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..errors import OohmgError
from ..posecodes import mirror_concept

FILES = ("texts/paraphrases.jsonl", "texts/paraphrases_heldout.jsonl")
METHODS = ("matching", "wordless", "text", "vposer-optimize")
STARTS = 8  # the diagnostic row "vposer-optimize, 8 starts": how good TPA's own optimum is, found from many starts


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of the proportion ``k / n`` (sound for small ``n`` and ``k`` near 0 or n)."""
    if n < 1 or not 0 <= k <= n:
        raise OohmgError(f"wilson needs 0 <= k <= n and n >= 1, got k={k}, n={n}")
    p, d = k / n, 1 + z * z / n
    centre, half = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p: how likely a split of the discordant texts at least this uneven is when
    neither method is better (a binomial test at 1/2 on the ``only_a + only_b`` texts one method alone hits)."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


def paired(hits_ref, hits, score_ref, score, n_boot: int = 10000, seed: int = 0) -> dict:
    """A method against a reference on the same texts: per-text hits (bool) and scores of each, ``(N,)``.

    Returns the difference in hits (method minus reference, as a count and in points of accuracy) with its
    paired bootstrap 95 % interval (``n_boot`` resamples of the texts, seeded: the same numbers every run),
    the discordant texts and McNemar's exact p, and the difference in mean score with its interval."""
    a, b = torch.as_tensor(hits_ref, dtype=torch.bool), torch.as_tensor(hits, dtype=torch.bool)
    sa, sb = torch.as_tensor(score_ref, dtype=torch.float64), torch.as_tensor(score, dtype=torch.float64)
    n = len(a)
    if n == 0 or not (len(b) == len(sa) == len(sb) == n):
        raise OohmgError(f"paired needs four non-empty sequences of one length, got {len(a)}, {len(b)}, "
                         f"{len(sa)}, {len(sb)}")
    idx = torch.randint(n, (n_boot, n), generator=torch.Generator().manual_seed(seed))
    dh = (b.double() - a.double())[idx].mean(1) * 100
    ds = (sb - sa)[idx].mean(1)
    q = torch.tensor([0.025, 0.975], dtype=torch.float64)
    only_a, only_b = int((a & ~b).sum()), int((b & ~a).sum())
    return {"hits_diff": only_b - only_a, "points": round(100 * (only_b - only_a) / n, 2),
            "points_ci95": [round(float(x), 2) for x in dh.quantile(q)],
            "reference_only": only_a, "method_only": only_b, "mcnemar_p": float(f"{mcnemar_p(only_a, only_b):.3g}"),
            "pipeline_score_diff": round(float((sb - sa).mean()), 4),
            "pipeline_score_diff_ci95": [round(float(x), 4) for x in ds.quantile(q)]}


def judge(poses: torch.Tensor, expected: list[str]) -> dict:
    """Geometric verdicts on ``(N, 24, 3)`` poses: hits, left/right swaps, per-concept hits."""
    return _judge(poses, expected)[0]


def _judge(poses: torch.Tensor, expected: list[str]) -> tuple[dict, list[bool]]:
    """``judge``'s verdicts and the per-text hits."""
    from .retrieval import per_concept, shown_concepts
    shown = shown_concepts(poses)
    hit = [c in s for c, s in zip(expected, shown)]
    swap = [mirror_concept(c) != c and mirror_concept(c) in s and c not in s for c, s in zip(expected, shown)]
    per = per_concept([{"concept": c, "hit": h} for c, h in zip(expected, hit)])
    k, n = sum(hit), len(hit)
    lo, hi = wilson(k, n)
    return ({"hits": k, "n": n, "accuracy": round(k / n, 4), "ci95": [round(lo, 3), round(hi, 3)],
             "lr_swaps": int(sum(swap)), "concepts_never_hit": sorted(c for c, d in per.items() if d["hits"] == 0)},
            hit)


@torch.no_grad()
def score_poses(poses: torch.Tensor, expected: list[str], text_feats: torch.Tensor, teacher, tpa) -> tuple:
    """One method's answers ``(N, 24, 3)`` to the suite's texts: ``(verdict, per-text hits, per-text pipeline
    scores (N,))``. The verdict is ``judge``'s plus ``pipeline_score`` (the teacher's cosine between the text's
    feature, ``text_feats`` (N, D) unit, and the pose's through the original pyrender pipeline), ``tpa_score``
    and ``tpa_pipeline_cos`` (TPA's pose feature against the pipeline's), each a mean over the texts."""
    pipe = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)
    by_tpa = F.normalize(tpa.encode_pose(poses).float(), dim=-1)
    verdict, hits = _judge(poses, expected)
    scores = (pipe * text_feats).sum(-1)
    return ({**verdict, "pipeline_score": round(float(scores.mean()), 4),
             "tpa_score": round(float((by_tpa * text_feats).sum(-1).mean()), 4),
             "tpa_pipeline_cos": round(float((by_tpa * pipe).sum(-1).mean()), 4)}, hits, scores)


def load_suite(files=FILES) -> tuple[list[str], list[str]]:
    """(texts, expected concepts) of the paraphrase files, in order."""
    from .retrieval import load_paraphrases
    rows = [r for f in files for r in load_paraphrases(f)]
    return [r["text"] for r in rows], [r["concept"] for r in rows]


def paraphrase_report(methods=METHODS, files=FILES, seed: int = 0, progress=None) -> dict:
    """Every method of ``methods`` (names of ``methods.POSE_METHODS``) on the suite, plus chance.

    Returns ``{"n": N, "files": [...], "rows": [{"method", "hits", "n", "accuracy", "ci95", "lr_swaps",
    "concepts_never_hit", "pipeline_score", "tpa_pipeline_cos"}, ...], "vs_matching": {method: paired(...)}}``
    (``vs_matching`` when ``"matching"`` is among ``methods``: every other row against it); chance is the row
    ``"random prior pose"`` (a pose decoded from z ~ N(0, I) per text, ``seed``). With
    ``"vposer-optimize"`` among ``methods`` also ``"vposer-optimize, 8 starts"`` (``STARTS``): where the
    single-start optimiser and the generators stop at the optimum nearest the mean pose, this one shows
    what TPA's objective gives when better optima are found."""
    from .methods import POSE_METHODS, pose_generator
    from ..prior import load_prior
    from ..skeleton import full_pose
    from ..teacher import load_teacher
    from ..tpa import load_tpa
    bad = [m for m in methods if m not in POSE_METHODS]
    if bad or not methods:
        raise OohmgError(f"unknown methods {bad or '(none)'}: use names from {', '.join(POSE_METHODS)}")
    texts, expected = load_suite(files)
    teacher, tpa, prior = load_teacher("mini"), load_tpa(), load_prior()
    with torch.no_grad():
        text_feats = F.normalize(teacher.encode_text(texts).float(), dim=-1)
    rows, per_text = [], {}

    def row(name, poses):
        verdict, hits, scores = score_poses(poses, expected, text_feats, teacher, tpa)
        per_text[name] = (hits, scores)
        r = {"method": name, **verdict}
        rows.append(r)
        if progress:
            progress(r)

    for m in methods:
        torch.manual_seed(seed)
        row(m, pose_generator(m).generate(texts))   # the optimisers need gradients: no no_grad here
        if m == "vposer-optimize":
            row(f"{m}, {STARTS} starts", pose_generator(m, starts=STARTS).generate(texts))
    z = torch.randn(len(texts), prior.config.latent_dim, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        row("random prior pose", full_pose(prior.decode_axis_angle(z).float()))
    out = {"n": len(texts), "files": list(files), "rows": rows}
    if "matching" in per_text:
        ref = per_text["matching"]
        out["vs_matching"] = {m: paired(ref[0], h, ref[1], s, seed=seed) for m, (h, s) in per_text.items()
                              if m != "matching"}
    return out


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def paired_table(report: dict) -> list[str]:
    """The README's table of ``report["vs_matching"]``: each method against Matching, text by text."""
    lines = ["| method | hits minus Matching's | 95 % interval (points) | only Matching / only this hits "
             "| McNemar p | pipeline score minus Matching's | 95 % interval |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for m, d in report["vs_matching"].items():
        (lo, hi), (slo, shi) = d["points_ci95"], d["pipeline_score_diff_ci95"]
        lines.append(f"| {m} | {d['hits_diff']:+d} ({d['points']:+.1f} points) | {lo:+.1f} to {hi:+.1f} "
                     f"| {d['reference_only']} / {d['method_only']} | {_p(d['mcnemar_p'])} "
                     f"| {d['pipeline_score_diff']:+.3f} | {slo:+.3f} to {shi:+.3f} |")
    return lines


def readme_table(report: dict) -> list[str]:
    """The README's table of ``paraphrase_report`` (``tests/test_heldout.py`` checks the README holds it)."""
    lines = ["| method | shows the concept | 95 % interval | left/right swaps | pipeline score | TPA's score "
             "| TPA vs pipeline cosine |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in report["rows"]:
        lo, hi = r["ci95"]
        lines.append(f"| {r['method']} | {r['hits']} / {r['n']} = {r['accuracy']:.2f} | {lo:.2f}-{hi:.2f} "
                     f"| {r['lr_swaps']} | {r['pipeline_score']:.3f} | {r['tpa_score']:.3f} "
                     f"| {r['tpa_pipeline_cos']:.3f} |")
    return lines


def refinement_table(report: dict, shown=(0, 1, 3, 5, 8)) -> list[str]:
    """The README's table of ``scripts/probe_refinement.py``'s curve (``assets/results/refinement_lite.json``):
    the generator's answer after each of ``shown`` step counts of ``TextToPose.refine``, on all the texts
    (dev / held-out hits in brackets), against Matching's pipeline score, text by text."""
    lines = ["| steps | shows the concept | pipeline score | minus Matching's (paired 95 % interval) |",
             "| --- | --- | --- | --- |"]
    cells = {0: "0 (the pull alone)", report["lite_refine_steps"]: f"**{report['lite_refine_steps']} (shipped)**"}
    for r in report["curve"]:
        if r["steps"] not in shown:
            continue
        a, d, h, v = r["all"], r["dev"]["hits"], r["heldout"]["hits"], r["all"]["vs_matching"]
        lo, hi = v["pipeline_score_diff_ci95"]
        row = [cells.get(r["steps"], str(r["steps"])), f"{a['hits']} ({d} / {h})", f"{a['pipeline_score']:.3f}",
               f"{v['pipeline_score_diff']:+.3f} ({lo:+.3f} to {hi:+.3f})"]
        if r["steps"] == report["lite_refine_steps"]:
            row[1:] = [f"**{c}**" for c in row[1:]]
        lines.append("| " + " | ".join(row) + " |")
    m = report["matching"]
    lines.append(f"| Matching | {m['all']['hits']} ({m['dev']['hits']} / {m['heldout']['hits']}) "
                 f"| {m['all']['pipeline_score']:.3f} | |")
    return lines
