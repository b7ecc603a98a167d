"""The human-evaluation study of the paper: the kit's questionnaire, and every piece of the study by its
old name (``study.aggregate``, ``study.StudyWidget``, ...).

Paper, supplementary Sec. 2.7 "Human Evaluation": "a subject will be provided with a text description and
several shuffled generation contents from different methods, following two queries in terms of text
consistency and realness. [...] 25 human evaluators [...] 50 questions (25 for pose and 25 for motion).
[...] we randomly change the order of the presentation order of different methods. There are three pose
generation methods and four motion generation methods. For the pose generation method with ranks 1st,
2nd, and 3rd, we assign scores 3, 2 and 1 [...] for the motion generation method with ranks 1st, 2nd, 3rd,
and 4th, we assign scores 4, 3, 2 and 1." In general, with ``n`` methods rank ``r`` scores ``n + 1 - r``.

The pieces, one module each, lowest first (each imports only those above it):

* ``study_questions``: :class:`StudyQuestion` (a text and one result per method), :func:`make_questions`,
  :func:`presentation_order` (the shuffle, seeded by participant and question, so that a resumed session
  shows the same order; the order shown is recorded with each answer), ranks and one answer record;
* ``study_answers``: :func:`append_answer` / :func:`read_answers`, a JSON-lines file per participant that
  is only ever appended to, under a lock; :func:`simulate_participant` / :func:`simulate_class`,
  synthetic participants with known method qualities, to test all of it;
* ``study_scores``: :func:`aggregate`, mean score per kind, method and criterion with a 95% interval by
  bootstrap over participants (and a t-interval), as :func:`score_table_markdown` or
  :func:`score_table_figure`;
* ``study_widget``: :class:`StudyWidget`, the questionnaire in a notebook (ipywidgets), and
  :func:`question_figure`, a static picture of one question;
* this module: the kit's study, its methods, texts and :func:`build_study`.
"""
from __future__ import annotations

import random
from typing import Sequence

import torch

from ..errors import OohmgError
from ..motion_features import FPS
from .study_answers import (AnswerFile, answer_files, answered_questions, answers_path, append_answer,
                            read_answers, simulate_class, simulate_participant)
from .study_questions import (CRITERIA, KINDS, QUERIES, RECORD_VERSION, StudyQuestion, check_ranks, make_answer,
                              make_questions, presentation_order, rank_scores)
from .study_scores import ScoreRow, StudyTable, aggregate, score_table_figure, score_table_markdown
from .study_widget import StudyWidget, question_figure

__all__ = [
    # questions (study_questions)
    "KINDS", "CRITERIA", "QUERIES", "RECORD_VERSION", "StudyQuestion", "make_questions", "presentation_order",
    "rank_scores", "check_ranks", "make_answer",
    # answer files and simulated participants (study_answers)
    "append_answer", "AnswerFile", "read_answers", "answered_questions", "answers_path", "answer_files",
    "simulate_participant", "simulate_class",
    # the score table (study_scores)
    "ScoreRow", "StudyTable", "aggregate", "score_table_markdown", "score_table_figure",
    # what a participant sees (study_widget)
    "StudyWidget", "question_figure",
    # the kit's study (here)
    "STUDY_POSE_METHODS", "STUDY_MOTION_METHODS", "POSE_METHODS", "MOTION_METHODS", "METHOD_LABELS",
    "STUDY_TEXTS", "default_pose_methods", "default_motion_methods", "study_texts", "build_study",
]


# ------------------------------------------------------------------------------------ the kit's study
# The paper's study compared three pose methods and four motion methods (Sec. 2.7). The kit's stand-ins,
# each a method the kit implements (AvatarCLIP and MotionCLIP are not reimplemented, see ``baselines``):
STUDY_POSE_METHODS = ("oohmg", "matching", "vposer_optimize")
STUDY_MOTION_METHODS = ("oohmg", "oohmg_no_initial_pose", "interpolation", "matching_window")
# The study's own names, spelt apart from ``eval.methods.POSE_METHODS`` (the CLI's ``pose --method``), where
# "oohmg" is "wordless" and "vposer_optimize" is "vposer-optimize", and from the CLI's motion methods
# ("matching-window"). They are the keys of the answer files already written, and the sorted names are what
# ``presentation_order`` shuffles: the registry's spelling would leave saved answers naming methods the
# study no longer has, and show every participant another order. The old names stay as aliases.
POSE_METHODS = STUDY_POSE_METHODS
MOTION_METHODS = STUDY_MOTION_METHODS
METHOD_LABELS = {
    "oohmg": "OOHMG (wordless text-to-pose generator; for motions: pose prompt + initial pose -> motion model)",
    "matching": "Matching (best bank pose by the teacher's score)",
    "vposer_optimize": "VPoserOptimize (prior latent optimised against TPA, per text)",
    "oohmg_no_initial_pose": "OOHMG without the initial pose (the text's pose alone in the prompt; Table 3)",
    "interpolation": "Interpolation (slerp through the text's Top5 bank poses)",
    "matching_window": "MatchingNearestWindow (the mocap window around the matched pose)",
}

# Free-form texts, none a caption template's wording: the first half says what a body *is doing* at a
# moment (good pose questions), the second what it *does* (good motion questions). build_study shuffles
# them with its seed; with the defaults the 25 pose and 25 motion questions get different texts.
STUDY_TEXTS = (
    "reaching for the sky", "a student raising her left hand to ask a question",
    "raising the right hand to take an oath", "imitating an airplane with wings spread wide",
    "sleepwalking like a zombie with arms stretched in front", "standing akimbo, looking impatient",
    "fingers laced on top of the head", "a bouncer with his arms folded", "crouching all the way down",
    "down on one knee to propose", "a fencer's long step forward with the front knee bent",
    "balancing like a flamingo on the left foot", "a flamingo stance on the right leg",
    "bending forward at the waist to pick something up", "touching the toes with straight legs",
    "leaning back to look at the ceiling", "leaning to the left side", "leaning to the right side",
    "sitting on an invisible chair", "a star shape with arms and legs spread", "a boxer's left jab",
    "throwing a right punch", "standing still with arms relaxed", "someone celebrating with both fists up",
    "a goalkeeper spreading out to block a shot",
    "a person doing jumping jacks", "someone walking forward", "a footballer kicking a ball with the right foot",
    "kicking forward with the left leg", "doing a squat and standing up again", "kneeling down slowly",
    "stepping into a lunge", "waving with the right hand", "raising both arms and lowering them",
    "a boxer throwing punches", "bending down to touch the toes", "stretching the arms out to the sides",
    "sitting down on a chair", "a dancer leaning to one side", "someone stretching after waking up",
    "marching on the spot", "reaching forward to grab something", "putting the hands on the hips",
    "crossing the arms", "balancing on one leg", "a person bowing", "doing a side stretch to the left",
    "a child hopping on one foot", "picking something up from the floor", "throwing a ball overhand",
)


def default_pose_methods(names: Sequence[str] = STUDY_POSE_METHODS, optimize_steps: int = 300) -> dict:
    """``{name: generate(texts) -> (N, 24, 3)}`` for the pose methods named (see ``METHOD_LABELS``),
    built from the shipped assets (text-to-pose generator, TPA, prior, bank, teacher)."""
    from ..eval import baselines
    from ..prior import load_prior
    from ..teacher import load_bank, load_teacher
    from ..text2pose import load_text2pose
    from ..tpa import load_tpa

    makers = {
        "oohmg": lambda: load_text2pose().generate,
        "matching": lambda: baselines.Matching(load_teacher("mini"), load_bank()).generate,
        "optimize": lambda: baselines.Optimize(load_tpa(), steps=optimize_steps).generate,
        "vposer_optimize": lambda: baselines.VPoserOptimize(load_tpa(), load_prior(), steps=optimize_steps).generate,
    }
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise OohmgError(f"unknown pose method(s) {unknown}: use some of {sorted(makers)}")
    return {n: makers[n]() for n in names}


def default_motion_methods(names: Sequence[str] = STUDY_MOTION_METHODS) -> dict:
    """``{name: generate(texts, T) -> [Motion]}`` for the motion methods named (see ``METHOD_LABELS``).
    Every result is a ``text2motion.Motion`` (``pose (T, 24, 3)``, ``trans (T, 3)``, 20 fps)."""
    from ..eval import baselines
    from .. import text2motion
    from ..teacher import load_bank, load_teacher

    fps = FPS
    matching = None

    def _matching():
        nonlocal matching
        if matching is None:
            matching = baselines.Matching(load_teacher("mini"), load_bank())
        return matching

    def wrap(gen):
        return lambda texts, T: [text2motion.Motion(p, t, fps) for p, t in gen(list(texts), T)]

    makers = {
        "oohmg": lambda: lambda texts, T: text2motion.text_to_motion(list(texts), T, initial_pose=True),
        "oohmg_no_initial_pose": lambda: lambda texts, T: text2motion.text_to_motion(list(texts), T, initial_pose=False),
        "interpolation": lambda: wrap(baselines.Interpolation(_matching()).generate_motions),
        "matching_window": lambda: wrap(baselines.MatchingNearestWindow(_matching(), fps=fps).generate_motions),
    }
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise OohmgError(f"unknown motion method(s) {unknown}: use some of {sorted(makers)}")
    return {n: makers[n]() for n in names}


def study_texts(texts: Sequence[str] | None = None, n_pose: int = 25, n_motion: int = 25,
                seed: int = 0) -> tuple[list[str], list[str]]:
    """The texts of the pose and of the motion questions: ``texts`` (default ``STUDY_TEXTS``) shuffled
    with ``seed``; the first ``n_pose`` for poses, the last ``n_motion`` for motions (disjoint when there
    are at least ``n_pose + n_motion`` texts). Without a seed-dependent shuffle the same text would always
    be a pose question."""
    texts = list(STUDY_TEXTS if texts is None else texts)
    for n, what in ((n_pose, "n_pose"), (n_motion, "n_motion")):
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise OohmgError(f"{what} must be a non-negative integer, got {n!r}")
    if n_pose + n_motion == 0:
        raise OohmgError("the study needs at least one question (n_pose + n_motion > 0)")
    if any(not isinstance(t, str) or not t.strip() for t in texts):
        raise OohmgError("study texts must be non-empty strings")
    if len(set(texts)) != len(texts):
        raise OohmgError("study texts must be distinct (a repeated text would be two identical questions)")
    if len(texts) < max(n_pose, n_motion):
        raise OohmgError(f"{len(texts)} texts are too few for {max(n_pose, n_motion)} questions of one kind")
    random.Random(seed).shuffle(texts)
    return texts[:n_pose], (texts[len(texts) - n_motion:] if n_motion else [])


def build_study(texts: Sequence[str] | None = None, seed: int = 0, n_pose: int = 25, n_motion: int = 25,
                T: int = 60, pose_methods: dict | None = None, motion_methods: dict | None = None) -> list[StudyQuestion]:
    """The paper's questionnaire (Sec. 2.7): ``n_pose`` pose questions (ids ``pose-00``...) and then
    ``n_motion`` motion questions (``motion-00``...), each a text with one result per method.

    texts / seed: see :func:`study_texts`. pose_methods: ``{name: generate(texts) -> (N, 24, 3)}``
    (default :func:`default_pose_methods`: OOHMG, Matching, VPoserOptimize); motion_methods:
    ``{name: generate(texts, T) -> [motion]}`` (default :func:`default_motion_methods`: OOHMG, OOHMG
    without the initial pose, Interpolation, MatchingNearestWindow), T frames (60 = 3 s at 20 fps).

    Every default method is deterministic (the motion model's latent is 0), so building the study again
    gives the same questions under the same ids: a participant's saved answers still refer to them. The
    presentation order is not chosen here but per participant (:func:`presentation_order`).
    """
    pose_texts, motion_texts = study_texts(texts, n_pose, n_motion, seed)
    questions: list[StudyQuestion] = []
    if pose_texts:
        pm = default_pose_methods() if pose_methods is None else dict(pose_methods)
        if len(pm) < 2:
            raise OohmgError(f"the pose questions need at least 2 methods, got {sorted(pm)}")
        questions += make_questions(pose_texts, {m: g(list(pose_texts)) for m, g in pm.items()}, "pose")
    if motion_texts:
        mm = default_motion_methods() if motion_methods is None else dict(motion_methods)
        if len(mm) < 2:
            raise OohmgError(f"the motion questions need at least 2 methods, got {sorted(mm)}")
        results = {m: [_as_motion(x) for x in g(list(motion_texts), T)] for m, g in mm.items()}
        questions += make_questions(motion_texts, results, "motion")
    return questions


def _as_motion(x):
    """A ``(pose, trans)`` pair (the baselines' and metrics' interface) -> a ``text2motion.Motion``."""
    if isinstance(x, (tuple, list)) and len(x) == 2:
        from ..text2motion import Motion
        return Motion(torch.as_tensor(x[0], dtype=torch.float32), torch.as_tensor(x[1], dtype=torch.float32), FPS)
    return x
