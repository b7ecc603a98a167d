"""Automatic pose captions: joint positions -> posecodes -> concepts -> varied English sentences.

The embedded teacher (``teacher``) stands in for the paper's foundation model (CLIP): it is trained
contrastively on (render of a pose, caption) pairs, and the captions come from here. The pipeline follows
PoseScript's automatic captioning (Delmas et al., ECCV 2022), re-written for the kit:

1. **posecodes** and 2. **concepts** (module ``posecodes``): measures and codes of the joints, and the
   26 named poses (``posecodes.CONCEPTS``) as rules over them.
3. **selection** (``_select``): the most salient facts first (concepts, then posture, then a random
   draw of body-part states weighted by salience), redundant facts removed ("touch toes" hides "bend
   forward").
4. **aggregation and sentences** (``_template``): one of many templates (full sentences, fragments,
   imperatives, noun phrases, several sentences) joins the facts; each fact has many verb / "with ..." /
   noun phrasings, from the lexicon (module ``lexicon``).

The poses the teacher is trained on come from ``pose_sampling`` (``example_pose``, ``concept_poses``,
``random_pose_within_limits``). This module re-exports the public names of ``posecodes``, ``lexicon``
and ``pose_sampling``, so ``from oohmg_lite.captions import concepts, example_pose`` keeps working.
"""
from __future__ import annotations

import random
import re

import numpy as np

from .errors import OohmgError
from .lexicon import (GLOBAL_STATES, LEX, PARTS, POSTURES, PREFIXES, REFLEXIVE, SIDED, STATES, SUBJECTS,
                      action_phrases, v3, ving)
from .pose_sampling import JOINT_LIMITS, coerce_rng, concept_poses, example_pose, random_pose_within_limits
from .posecodes import (CODES, CONCEPTS, MEASURES, STAND_PELVIS_HEIGHT, as_joints, body_frame, concept_matrix,
                        concept_rules, concepts, posecodes)

__all__ = ["CODES", "CONCEPTS", "JOINT_LIMITS", "MEASURES", "STAND_PELVIS_HEIGHT", "action_phrases",
           "body_frame", "caption", "captions", "concept_matrix", "concept_poses", "concepts", "example_pose",
           "posecodes", "random_pose_within_limits"]

# ----------------------------------------------------------------------------------------------------
# Selection, aggregation, sentences
# ----------------------------------------------------------------------------------------------------

# Concepts in order of salience; when several fire, the first is the caption's main fact.
_PRIORITY = ["star", "touch toes", "left front kick", "right front kick", "squat", "kneel", "lunge", "sit",
             "stand on left leg", "stand on right leg", "bend forward", "lean back", "lean left", "lean right",
             "arms up", "left arm up", "right arm up", "arms out", "arms forward", "hands on hips",
             "hands on head", "arms crossed", "left punch", "right punch", "stride", "neutral stand"]
_HIDES = {  # a concept makes these facts redundant (substrings of concept / code names)
    "star": ["arms up", "hand above head", "hands wide", "feet wide", "hand out", "elbow straight"],
    "touch toes": ["bend forward", "hand below knee", "hand low", "upside down", "hand behind", "hands behind"],
    "left front kick": ["stand on right leg", "left foot", "left knee raised", "left knee straight"],
    "right front kick": ["stand on left leg", "right foot", "right knee raised", "right knee straight"],
    "squat": ["knee bent", "knees bent", "knee raised", "knees raised"], "kneel": ["knee down", "knee bent", "knees down", "knees bent"],
    "lunge": ["knee bent", "foot forward", "stride", "knee raised"], "sit": ["knee bent", "knee raised", "knees"],
    "stand on left leg": ["right foot lifted"], "stand on right leg": ["left foot lifted"],
    "arms up": ["hand above head", "hands above head"], "left arm up": ["left hand above head", "right hand low"],
    "right arm up": ["right hand above head", "left hand low"],
    "arms out": ["hand out", "hands out", "hands wide", "elbow straight", "elbows straight", "shoulder height"],
    "arms forward": ["hand forward", "hands forward", "shoulder height", "elbow straight", "elbows straight"],
    "hands on hips": ["elbow bent", "elbows bent", "hand low", "hands low"],
    "hands on head": ["hand on head", "hands on head", "elbow bent", "elbows bent", "above head"],
    "arms crossed": ["past midline", "elbow bent", "elbows bent"],
    "left punch": ["left elbow straight", "left hand forward", "left hand at shoulder"],
    "right punch": ["right elbow straight", "right hand forward", "right hand at shoulder"],
    "stride": ["foot forward"], "bend forward": ["upright", "upside down"], "lean back": ["upright"],
    "lean left": ["upright"], "lean right": ["upright"],
    "neutral stand": ["hand low", "hands low", "feet together", "upright", "straight", "standing"],
}


def _and_join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _plural_noun(noun: str) -> bool:
    last = noun.split()[-1]
    return last.endswith("s") and last not in ("pelvis", "torso")


class _Fact:
    """One thing to say: verb phrases (base form), "with" phrases, noun phrases, a salience."""

    __slots__ = ("key", "v", "w", "n", "clauses", "slots", "salience")

    def __init__(self, key, v=(), w=(), n=(), clauses=(), slots=None, salience=1.0):
        self.key, self.v, self.w, self.n = key, list(v), list(w), list(n)
        self.clauses = list(clauses)  # (noun, adjective) pairs: "the left elbow" + "bent"
        self.slots = slots or {}
        self.salience = salience


def _concept_fact(name: str, m_row: dict) -> _Fact:
    lex = LEX[SIDED.get(name, name)]
    side = "left" if "left" in name else "right"
    lead = "left" if m_row["feet_front"] > 0 else "right"
    slots = {"side": side, "other": "right" if side == "left" else "left",
             "lead": lead, "trail": "right" if lead == "left" else "left"}
    return _Fact(name, lex["v"], lex["w"], lex["n"], slots=slots, salience=3.0)


def _build_state_facts() -> tuple[list, list]:
    """All body-part facts, built once: per suffix (left, right, both) and the global ones."""
    plural = {"elbow": "elbows", "knee": "knees", "hand": "hands", "foot": "feet"}
    sided = []
    for suffix, (part, adjs, verbs, sal) in STATES.items():
        sing, plur = PARTS[part]
        first, _, rest = suffix.partition(" ")
        both = _Fact(f"both {plural[first]} {rest}", [], clauses=[(nn, a) for nn in plur for a in adjs],
                     salience=sal * 1.2)
        one = [_Fact(f"{side} {suffix}", [v.replace("{s}", side) for v in verbs],
                     clauses=[(nn.replace("{s}", side), a) for nn in sing for a in adjs], salience=sal)
               for side in ("left", "right")]
        sided.append((suffix, one[0], one[1], both))
    glob = [(code, _Fact(code, verbs, clauses=[(nn, a) for nn in nouns for a in adjs], salience=sal))
            for code, (nouns, adjs, verbs, sal) in GLOBAL_STATES.items()]
    return sided, glob


_SIDED_FACTS, _GLOBAL_FACTS = _build_state_facts()


def _state_facts(on: set) -> list[_Fact]:
    """Codes that hold -> body-part facts, left + right merged into "both" (PoseScript's aggregation)."""
    facts = []
    for suffix, left, right, both in _SIDED_FACTS:
        l, r = f"left {suffix}" in on, f"right {suffix}" in on
        if l and r:
            facts.append(both)
        elif l:
            facts.append(left)
        elif r:
            facts.append(right)
    facts += [f for code, f in _GLOBAL_FACTS if code in on]
    return facts


class _Writer:
    """Turns facts into text for one subject; every choice goes through ``rng``."""

    def __init__(self, rng: random.Random, subject: tuple | None, imperative: bool = False):
        self.rng = rng
        if imperative:
            self.subj, self.pos, self.pron = "", "your", "you"
        elif subject is None:
            self.subj, self.pos, self.pron = "", rng.choice(["the", "the", "their"]), "they"
        else:
            self.subj, self.pos, self.pron = subject
        self.plural = self.pron in ("they", "you")

    def fill(self, text: str, fact: _Fact) -> str:
        pos = self.pos if (self.pos == "your" or self.rng.random() < 0.7) else "the"
        out = text.replace("{p} ", (pos + " ") if pos else "").replace("{self}", REFLEXIVE.get(pos, "oneself"))
        for k, v in fact.slots.items():
            out = out.replace("{" + k + "}", v)
        return re.sub(r"\s+", " ", out).strip()

    def verb(self, fact: _Fact, form: str, pronoun: bool = False) -> str:
        """form "v3" agrees with the subject (singular) or, with ``pronoun``, with "they" / "he"."""
        v = self.fill(self.rng.choice(fact.v), fact)
        if form == "v3":
            return v3(v, pronoun and self.plural)
        return ving(v) if form == "ving" else v.replace(" & ", " and ")

    def with_(self, fact: _Fact) -> str:
        if fact.clauses and (not fact.w or self.rng.random() < 0.7):
            noun, adj = self.rng.choice(fact.clauses)
            return self.fill(f"{noun} {adj}", fact)
        return self.fill(self.rng.choice(fact.w), fact)

    def clause(self, fact: _Fact) -> str:
        """A full clause: "his left elbow is bent" or "he squats"."""
        if fact.clauses and (not fact.v or self.rng.random() < 0.6):
            noun, adj = self.rng.choice(fact.clauses)
            noun = self.fill(noun, fact)
            return f"{noun} {'are' if _plural_noun(noun) else 'is'} {self.fill(adj, fact)}"
        return f"{self.pron} {self.verb(fact, 'v3', pronoun=True)}"

    def noun(self, fact: _Fact) -> str:
        return self.fill(self.rng.choice(fact.n), fact)

    def tail(self, extras: list[_Fact], form: str | None) -> str:
        """Attach the extra facts: ", raises both arms and ..." / " with both arms raised" / " while ..."."""
        if not extras:
            return ""
        rng = self.rng
        verbs, withs, during = [], [], []
        for f in extras:
            if form and f.v and (rng.random() < 0.45 or not (f.w or f.clauses)):
                verbs.append(f)
            elif f.w or f.clauses:
                withs.append(f)
            elif f.n:
                during.append(f)  # an action without a verb slot: "during a dance"
        out = ""
        if verbs:
            if form in ("v3", "base") and len(verbs) == 1 and rng.random() < 0.3:
                out += " while " + self.verb(verbs[0], "ving")
            else:
                vs = [self.verb(f, form) for f in verbs]
                out += (", " + ", ".join(vs[:-1]) if len(vs) > 1 else "") + " and " + vs[-1]
        if withs:
            ws = [self.with_(f) for f in withs]
            out += rng.choice([" with ", " with ", ", with ", ", "]) + _and_join(ws)
        for f in during:
            out += rng.choice([" during ", ", in the middle of ", " in "]) + self.noun(f)
        return out


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _finish(text: str, rng: random.Random, sentence: bool) -> str:
    text = re.sub(r"\s+", " ", text).strip().replace(" ,", ",")
    if sentence or rng.random() < 0.5:
        text = text[0].upper() + text[1:]
    if sentence and rng.random() < 0.85:
        text += "."
    return text


def _realise(facts: list[_Fact], action: dict | None, rng: random.Random) -> str:
    """Write the facts (``facts[0]`` is the main one); the clip's action leads or rides along."""
    if action is None:
        return _template(facts, rng)
    act = _Fact("action:" + action["name"], action["v"], [], action["n"], salience=5.0)
    if rng.random() < 0.7:
        return _template([act] + facts, rng)
    text = _template(facts, rng)
    dot = text.endswith(".")
    W = _Writer(rng, None)
    tail = rng.choice([f", while {W.verb(act, 'ving')}", f" during {W.noun(act)}", f", in the middle of {W.noun(act)}",
                       f" ({W.verb(act, 'ving')})", f", {W.verb(act, 'ving')}"])
    return text.rstrip(".") + tail + ("." if dot else "")


def _template(facts: list[_Fact], rng: random.Random) -> str:
    """Pick one of the templates and write the facts into it."""
    main, extras = facts[0], facts[1:]
    subject = rng.choice(SUBJECTS)
    t = rng.random()
    has_v, has_n = bool(main.v), bool(main.n)
    if not has_v:
        # A body-part state as the main fact: "a person stands with the left elbow bent".
        W = _Writer(rng, subject if rng.random() < 0.7 else None)
        lead = rng.choice(["stands", "is standing", "poses", "is posing", "is shown", "appears", "holds a pose"]) \
            if W.subj else rng.choice(["standing", "posing", "", ""])
        if not W.subj and t < 0.4:
            return _finish(", ".join(W.with_(f) for f in [main] + extras), rng, False)
        if t < 0.7 or not W.subj:
            return _finish(f"{W.subj} {lead} with {_and_join([W.with_(f) for f in [main] + extras])}",
                           rng, bool(W.subj))
        return _finish(". ".join(_cap(W.clause(f)) for f in [main] + extras), rng, True)
    if t < 0.16:   # "A man squats, raises both arms and ..."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(main, 'v3')}{W.tail(extras, 'v3')}", rng, True)
    if t < 0.28:   # "A woman is squatting with ..."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} is {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, True)
    if t < 0.40:   # "someone squatting with both arms raised"
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.50:   # "squatting with both arms raised"
        W = _Writer(rng, None)
        return _finish(f"{W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.58:   # imperative: "Squat down and raise your arms."
        W = _Writer(rng, None, imperative=True)
        return _finish(f"{W.verb(main, 'base')}{W.tail(extras, 'base')}", rng, True)
    if t < 0.66 and has_n:   # "a deep squat with both arms raised"
        W = _Writer(rng, None)
        return _finish(f"{W.noun(main)}{W.tail(extras, None)}", rng, False)
    if t < 0.72:   # "a photo of a man squatting ..." / "a render of a deep squat"
        W = _Writer(rng, subject)
        pre = rng.choice(PREFIXES)
        if has_n and rng.random() < 0.3:
            return _finish(f"{pre} {W.noun(main)}{W.tail(extras, None)}", rng, False)
        return _finish(f"{pre} {W.subj} {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.80 and main.w and not main.key.startswith("action"):   # "arms raised above the head, knees bent"
        W = _Writer(rng, subject if rng.random() < 0.3 else None)
        ws = [W.with_(f) if (f.w or f.clauses) else W.verb(f, "ving") for f in [main] + extras]
        return _finish(", ".join(ws), rng, False)
    if t < 0.88:   # several sentences: "A man squats. His left elbow is bent."
        W = _Writer(rng, subject)
        parts = [f"{W.subj} {W.verb(main, 'v3')}"] + [W.clause(f) for f in extras]
        return _finish(". ".join(_cap(p) for p in parts), rng, True)
    if t < 0.93 and extras and extras[0].v:   # "A person raises both arms while squatting."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(extras[0], 'v3')} while {W.verb(main, 'ving')}{W.tail(extras[1:], None)}",
                       rng, True)
    if has_n and not main.key.startswith("action") and rng.random() < 0.5:   # "a woman in a deep squat"
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} in {W.noun(main)}{W.tail(extras, None)}", rng, False)
    W = _Writer(rng, subject)   # "here, a man who is squatting"
    lead = rng.choice(["here,", "in this image,", "this shows", "we see", "the pose shows", ""])
    return _finish(f"{lead} {W.subj} who is {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)


def _select(con: set, on: set, m_row: dict, rng: random.Random, n_facts: int | None) -> list[_Fact]:
    """Most salient facts first: concepts, then postures, then body-part states drawn by salience."""
    n = n_facts if n_facts is not None else rng.choice([1, 2, 2, 3, 3, 3, 4, 4, 5])
    n = max(1, int(n))
    hidden = [h for c in con for h in _HIDES.get(c, [])]
    cons = [c for c in _PRIORITY if c in con and not any(h == c for h in hidden)]
    if len(cons) > 1 and rng.random() < 0.3:  # the main fact is not always the leg concept
        cons[0], cons[1] = cons[1], cons[0]
    facts = [_concept_fact(c, m_row) for c in cons]
    postures = [p for p in POSTURES if p in on and not any(h in p for h in hidden)]
    for p in postures:
        if p != "standing" or not facts:
            lex = LEX[p]
            facts.append(_Fact(p, lex["v"], lex["w"], lex["n"], salience=POSTURES[p]))
    facts = facts[:n]
    if any("below knee" in c for c in on):
        hidden = hidden + ["hand low", "hands low"]
    pool = [f for f in _state_facts(on) if not any(h in f.key for h in hidden)]
    while len(facts) < n and pool:
        w = [f.salience for f in pool]
        i = rng.choices(range(len(pool)), weights=w)[0]
        facts.append(pool.pop(i))
    if not facts:
        facts = [_Fact("pose", ["pose", "strike a pose", "hold a pose", "stand"], ["posing"],
                       ["a pose", "a body pose", "a posture"])]
    return facts


def _rows(joints):
    """Batched posecodes -> per-row (concepts, codes, measures) for the sentence writer."""
    J, _ = as_joints(joints)
    m = posecodes(J)
    rules = concept_rules(m)
    code_names = [k for k, v in m.items() if v.dtype == bool]
    C = np.stack([rules[c] for c in CONCEPTS], -1)
    S = np.stack([m[k] for k in code_names], -1)
    ff = m["feet_front"]
    for i in range(len(J)):
        yield ({CONCEPTS[k] for k in np.flatnonzero(C[i])}, {code_names[k] for k in np.flatnonzero(S[i])},
               {"feet_front": float(ff[i])})


def caption(joints, rng, n_facts: int | None = None, action: str | None = None) -> str:
    """One caption of one pose: ``(24, 3)`` joints (torch or numpy) -> str.

    rng: ``random.Random``, numpy ``Generator`` or int seed; n_facts: how many pose facts to say (default:
    1 to 5 at random; concepts first); action: a mocap clip name ("walk", "getup_facedown", "dance_a").
    """
    J, lead = as_joints(joints)
    if len(J) != 1:
        raise OohmgError(f"caption() takes one pose (24, 3); use captions() for a batch, got shape {lead}")
    act = action_phrases(action) if action is not None else None
    r = coerce_rng(rng, random.Random)
    con, on, row = next(_rows(J))
    return _realise(_select(con, on, row, r, n_facts), act, r)


def caption_seeds(seed: int, n: int, offset: int = 0) -> list[int]:
    """The seeds of ``n`` captions per pose for a config's ``seed``: ``offset + 1000 seed + k``, a block of
    1000 per config seed; ``offset`` keeps one use's captions apart from another's (the teacher's training
    captions use 0, its held-out ones 10,000, the Text-mode generator's 500)."""
    return [offset + seed * 1000 + k for k in range(n)]


def captions(joints_batch, seed: int = 0, n_facts: int | None = None, actions=None) -> list[str]:
    """Captions of a batch ``(N, 24, 3)`` of joints: one per pose, pose ``i`` seeded by ``(seed, i)``.

    actions: None, one clip name for all, or a list of N names (None entries allowed). Deterministic for a
    fixed seed, independent of how the batch is split. About 10k captions a second.
    """
    J, lead = as_joints(joints_batch)
    if len(lead) != 1:
        raise OohmgError(f"captions() takes a batch (N, 24, 3), got leading shape {lead}")
    if actions is None or isinstance(actions, str):
        actions = [actions] * len(J)
    if len(actions) != len(J):
        raise OohmgError(f"actions has {len(actions)} entries for {len(J)} poses")
    cache: dict = {}
    out = []
    for i, (con, on, row) in enumerate(_rows(J)):
        r = random.Random(int(seed) * 1_000_003 + i)
        a = actions[i]
        if a is not None and a not in cache:
            cache[a] = action_phrases(a)
        out.append(_realise(_select(con, on, row, r, n_facts), cache.get(a) if a is not None else None, r))
    return out

