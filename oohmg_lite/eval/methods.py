"""Every text-to-pose method of the kit by name: the paper's generator (wordless and Text mode) and its
baselines (supplementary 2.1). One place that the CLI's ``pose --method``, the playground and the held-out
suite (``heldout``) build them from. Imports nothing heavy until a method is asked for."""
from __future__ import annotations

from ..errors import OohmgError

POSE_METHODS = ("wordless", "text", "matching", "optimize", "vposer-optimize")
TEXT_MODE_WEIGHTS = "text2pose/t2p_text_lite.pt"  # made by: train t2p --mode text (no pull)


GENERATORS = ("wordless", "text")


def pose_generator(method: str, objective: str = "tpa", starts: int = 1, seed: int = 0):
    """The object whose ``generate(texts) -> (N, 24, 3)`` implements ``method``; ``objective`` is the
    optimisers' ("tpa", or "pipeline": through the differentiable torch renderer, AvatarCLIP's way);
    ``starts`` / ``seed``: VPoserOptimize's number of starts and the seed of those drawn from the prior
    (``baselines.VPoserOptimize``). The generators (``GENERATORS``) also take ``generate(texts,
    refine_steps=N)``: their steps of TPA from the answer (``TextToPose.refine``; default the file's)."""
    if starts != 1 and method != "vposer-optimize":
        raise OohmgError(f"pose: --starts applies to --method vposer-optimize, not {method}")
    if method not in POSE_METHODS:
        raise OohmgError(f"unknown pose method {method!r}: use one of {', '.join(POSE_METHODS)}")
    if objective != "tpa" and method not in ("optimize", "vposer-optimize"):
        raise OohmgError(f"pose: --objective applies to --method optimize and vposer-optimize, not {method}")
    if method in GENERATORS:
        from ..text2pose import load_text2pose
        return load_text2pose() if method == "wordless" else load_text2pose(TEXT_MODE_WEIGHTS)
    from . import baselines
    if method == "matching":
        return baselines.Matching()
    from ..prior import load_prior
    from ..tpa import load_tpa
    if method == "optimize":
        return baselines.Optimize(load_tpa(), objective=objective)
    return baselines.VPoserOptimize(load_tpa(), load_prior(), objective=objective, starts=starts, seed=seed)
