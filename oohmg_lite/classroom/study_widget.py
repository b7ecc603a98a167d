"""What a participant sees: the questionnaire in a notebook (:class:`StudyWidget`, ipywidgets) and a static
picture of one question (:func:`question_figure`, for a printed questionnaire or a check before class).

Both show the results under neutral labels A, B, C... in the participant's presentation order (Sec. 2.7:
"we randomly change the order of the presentation order of different methods"); the answers keep the real
method names.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..errors import OohmgError
from .study_answers import answered_questions, append_answer
from .study_questions import CRITERIA, QUERIES, StudyQuestion, _item_pose, make_answer, presentation_order


# ----------------------------------------------------------------------------------------------- widget
def _item_image(q: StudyQuestion, method: str, dpi: int) -> bytes:
    """A static PNG of one result: the skeleton of a pose, or a filmstrip of a motion (``viz``)."""
    from . import viz
    from ..skeleton import forward_kinematics

    pose, trans = _item_pose(q.items[method])
    trans = None if trans is None else torch.as_tensor(trans, dtype=torch.float32)
    joints = forward_kinematics(pose, trans)
    if q.kind == "pose":
        fig = viz.pose_grid(joints[None], legend=False, panel_size=2.2)
    else:
        fig = viz.motion_filmstrip(joints, n=4, view="side", trajectory=False, titles=False, panel_size=1.5)
    return viz.figure_png(fig, dpi=dpi)


class StudyWidget:
    """The questionnaire in a notebook (ipywidgets); display it with ``display(w)`` or as a cell's value.

    Shows "question k of N", the text, the results side by side under neutral labels A, B, C... in the
    participant's presentation order, and under each two rank selectors (realness, consistency). "Next"
    checks that each criterion's ranks are a permutation of 1..n, appends the answer to ``path`` (keyed
    by the real method names, with the order shown) and moves on. Questions already answered by this
    participant in ``path`` are skipped, so a closed notebook resumes where it stopped.

    view: ``"image"`` (static ``viz`` pictures, work everywhere) or ``"3d"`` (``widgets.PoseViewer`` /
    ``MotionPlayer``, needs a live kernel). For tests: set ``selectors[i][criterion].value`` and call
    ``next_button.click()``.
    """

    def __init__(self, questions: Sequence[StudyQuestion], participant: str, path, seed: int = 0,
                 view: str = "image", dpi: int = 60):
        import ipywidgets as W

        if not isinstance(participant, str) or not participant.strip():
            raise OohmgError("participant must be a non-empty string (a name or an anonymous code)")
        questions = list(questions)
        if not questions:
            raise OohmgError("the study needs at least one question")
        ids = [q.id for q in questions]
        if len(set(ids)) != len(ids):
            raise OohmgError("question ids must be unique")
        if view not in ("image", "3d"):
            raise OohmgError(f"view must be 'image' or '3d', got {view!r}")
        self.questions, self.participant, self.path = questions, participant.strip(), Path(path)
        self.seed, self.view, self.dpi = seed, view, dpi
        done = answered_questions(self.path, self.participant)
        self._todo = [i for i, q in enumerate(questions) if q.id not in done]
        self._pos = 0
        self._W = W
        self.progress = W.HTML()
        self.prompt = W.HTML()
        self.items_box = W.HBox(layout=W.Layout(flex_flow="row wrap"))
        self.status = W.HTML()
        self.next_button = W.Button(description="Next", button_style="primary", icon="arrow-right")
        self.next_button.on_click(self._on_next)
        self.widget = W.VBox([self.progress, self.prompt, self.items_box, W.HBox([self.next_button, self.status])])
        self.selectors: list[dict] = []
        self.order: list[str] = []
        self._show()

    # -- state
    @property
    def current(self) -> StudyQuestion | None:
        """The question on screen (None when all are answered)."""
        return self.questions[self._todo[self._pos]] if self._pos < len(self._todo) else None

    @property
    def finished(self) -> bool:
        return self.current is None

    def _ipython_display_(self):
        from IPython.display import display
        display(self.widget)

    # -- drawing
    def _show(self) -> None:
        W = self._W
        q = self.current
        if q is None:
            self.progress.value = f"<b>All {len(self.questions)} questions answered. Thank you!</b>"
            self.prompt.value, self.items_box.children, self.selectors = "", (), []
            self.next_button.disabled = True
            return
        k = self._todo[self._pos] + 1
        self.progress.value = f"question {k} of {len(self.questions)}"
        self.prompt.value = (f"<h3>&ldquo;{_html(q.text)}&rdquo;</h3>"
                             f"<p>Rank the {len(q.items)} {q.kind}s below. Realness: "
                             f"{QUERIES['realness'].format(kind=q.kind)} Consistency: {QUERIES['consistency']}</p>")
        self.order = presentation_order(q, self.participant, self.seed)
        n = len(self.order)
        options = [("-", 0)] + [(_ordinal(r), r) for r in range(1, n + 1)]
        cards, self.selectors = [], []
        for i, m in enumerate(self.order):
            sel = {c: W.Dropdown(options=options, value=0, description=c, layout=W.Layout(width="200px"))
                   for c in CRITERIA}
            self.selectors.append(sel)
            cards.append(W.VBox([W.HTML(f"<b>{chr(65 + i)}</b>"), self._item_view(q, m), *sel.values()],
                                layout=W.Layout(border="1px solid #ddd", padding="4px", margin="2px")))
        self.items_box.children = cards
        self.status.value = ""
        self._shown_at = time.monotonic()

    def _item_view(self, q: StudyQuestion, method: str):
        if self.view == "3d":
            from . import widgets
            pose, trans = _item_pose(q.items[method])
            size = dict(width=260, height=260)
            if q.kind == "pose":
                return widgets.PoseViewer(pose, **size)
            # the motion's own fps (the study's motions are the model's 20 fps when a bare tensor is given)
            fps = getattr(q.items[method], "fps", None) or 20.0
            return widgets.MotionPlayer(pose, trans=trans, fps=fps, **size)
        return self._W.Image(value=_item_image(q, method, self.dpi), format="png")

    # -- answering
    def ranks(self) -> dict:
        """``{criterion: {method: rank}}`` as currently selected (0 = not chosen yet)."""
        return {c: {m: int(self.selectors[i][c].value) for i, m in enumerate(self.order)} for c in CRITERIA}

    def _on_next(self, _button=None) -> None:
        q = self.current
        if q is None:
            return
        r = self.ranks()
        n = len(self.order)
        for c in CRITERIA:
            if sorted(r[c].values()) != list(range(1, n + 1)):
                self.status.value = (f"<span style='color:#c00'>{c}: give each of A..{chr(64 + n)} a different "
                                     f"rank from 1 to {n}</span>")
                return
        rec = make_answer(q, self.participant, self.order, r["realness"], r["consistency"], self.seed,
                          elapsed_s=time.monotonic() - self._shown_at)
        append_answer(self.path, rec)
        self._pos += 1
        self._show()


def _ordinal(r: int) -> str:
    return f"{r}{'st' if r == 1 else 'nd' if r == 2 else 'rd' if r == 3 else 'th'}"


def _html(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# ------------------------------------------------------------------------------------------ pictures
def question_figure(question: StudyQuestion, participant: str = "preview", seed: int = 0, frames: int = 5,
                    mesh: bool = True):
    """A static picture of one question as ``participant`` sees it: the results under the neutral labels
    A, B, C... in their presentation order (a pose per panel, in 3D; a motion as a row of ``frames``
    evenly spaced frames, from the side). ``mesh``: the body (default) or the bare skeleton. For a printed
    questionnaire, or to check a study before a class takes it; the answer key is
    ``presentation_order(question, participant, seed)``."""
    from . import viz

    order = presentation_order(question, participant, seed)
    letters = [chr(65 + i) for i in range(len(order))]
    if question.kind == "pose":
        poses = torch.stack([_item_pose(question.items[m])[0] for m in order])
        return viz.pose_grid(poses=poses, titles=letters, ncols=len(order), mesh=mesh, view="3d", legend=False,
                             panel_size=2.2)
    poses, trans, titles = [], [], []
    for letter, m in zip(letters, order):
        pose, tr = _item_pose(question.items[m])
        tr = torch.zeros(len(pose), 3) if tr is None else torch.as_tensor(tr, dtype=torch.float32)
        idx = np.unique(np.linspace(0, len(pose) - 1, max(1, min(frames, len(pose)))).round().astype(int))
        poses += [pose[i] for i in idx]
        trans += [tr[i] for i in idx]
        titles += [f"{letter}  frame {i}" for i in idx]
    return viz.pose_grid(poses=torch.stack(poses), trans=torch.stack(trans), titles=titles,
                         ncols=len(poses) // len(order), view="side", mesh=mesh, legend=False, panel_size=1.6)
