"""The playground of notebook 07: any text -> every method's pose, live in 3D, with its teacher score; a
keyframe timeline -> a motion, played in the browser and downloadable as BVH / GLB.

Like ``widgets`` and ``study``, this module *consumes* the method and sits apart from it: it only calls
the generators (``text2pose``), the baselines (``baselines.Matching``, ``baselines.VPoserOptimize``), the
motion model (``text2motion.keys_to_motion``) and the exporters (``export``), and shows what they return.

Two rules shape it:

- **Answer fast, say when it is slow.** A text goes first to the one-forward-pass methods (the wordless
  generator, the Text-mode generator, Matching), whose poses and scores are shown at once (tens of
  milliseconds); then to VPoserOptimize, which runs an optimisation per text (about half a second), while
  the status line says so. ``timings_ms`` keeps what each step took.
- **Callbacks are plain methods.** ``pose_for_text``, ``add_key``, ``move_key``, ``delete_key``,
  ``make_motion`` and ``export`` do the work and are what the buttons call, so tests (and a script) drive
  the playground from Python exactly as a click does.

The teacher score is the paper's CLIP score with the kit's teacher: the cosine of the text's feature and the
**rendered** original pipeline's feature of the pose (never TPA's estimate, which two of the methods
optimise).
"""
from __future__ import annotations

import base64
import contextlib
import functools
import html
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import ipywidgets as W
import torch

from . import viz
from ..errors import OohmgError
from .widgets import MotionPlayer, PoseViewer, StaticFallback

METHODS = ("wordless", "text", "matching", "vposer-optimize")   # the CLI's --method names
LABELS = {"wordless": "OOHMG (wordless)", "text": "Text mode", "matching": "Matching",
          "vposer-optimize": "VPoserOptimize"}
SLOW = {"vposer-optimize"}              # methods that optimise per text: run after the others are shown
DEFAULT_KEYS = ((0, "standing still"), (40, "arms raised above the head"))
OPTIMIZE_STEPS = 300                    # notebook 05's cap: most texts have converged by then
THREADS = 1                             # these networks are tiny: a second thread only adds contention


def _threads(fn):
    """Run ``fn`` with ``THREADS`` torch intra-op threads, restored afterwards (on a shared two-core machine
    two threads made VPoserOptimize many times slower than one)."""
    @functools.wraps(fn)
    def run(*args, **kwargs):
        was = torch.get_num_threads()
        torch.set_num_threads(THREADS)
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_num_threads(was)
    return run


@dataclass
class Models:
    """What the playground runs, loaded once: the teacher (for scores), the four pose methods and the
    motion model. ``Models.load()`` gives the shipped ones."""

    teacher: object
    methods: dict
    motion_model: object
    wordless: object

    @classmethod
    def load(cls, optimize_steps: int = OPTIMIZE_STEPS) -> "Models":
        from ..eval.baselines import Matching, VPoserOptimize
        from ..eval.methods import TEXT_MODE_WEIGHTS
        from ..motion import load_motion_model
        from ..prior import load_prior
        from ..teacher import load_bank, load_teacher
        from ..text2pose import load_text2pose
        from ..tpa import load_tpa

        teacher, tpa, prior = load_teacher("mini"), load_tpa(), load_prior()
        wordless = load_text2pose()
        methods = {"wordless": wordless.generate,
                   "text": load_text2pose(TEXT_MODE_WEIGHTS).generate,
                   "matching": Matching(teacher, load_bank()).generate,
                   "vposer-optimize": VPoserOptimize(tpa, prior, steps=optimize_steps).generate}
        return cls(teacher, methods, load_motion_model(), wordless)


def teacher_scores(teacher, text: str, poses: torch.Tensor) -> torch.Tensor:
    """``(N,)`` cosines of ``text``'s teacher feature and each ``(N, 24, 3)`` pose's rendered pipeline feature."""
    with torch.no_grad():
        return (teacher.original_pipeline(poses) @ teacher.encode_text([text])[0]).float()


def _check_text(text) -> str:
    if not isinstance(text, str) or not text.strip():
        raise OohmgError("type a text first (it is empty)")
    return text.strip()


class Timeline:
    """Keys ``[(frame, text)]`` of a motion of ``T`` frames, kept sorted by frame, one key per frame."""

    def __init__(self, keys=DEFAULT_KEYS, T: int = 60):
        self.T = int(T)
        self.keys: list[tuple[int, str]] = []
        for f, t in keys:
            self.add(f, t)

    def _frame(self, frame) -> int:
        if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < self.T:
            raise OohmgError(f"a key's frame must be an integer in [0, {self.T - 1}], got {frame!r}")
        return frame

    def add(self, frame: int, text: str) -> None:
        frame, text = self._frame(frame), _check_text(text)
        if any(f == frame for f, _ in self.keys):
            raise OohmgError(f"frame {frame} already has a key: move or delete it first")
        self.keys = sorted(self.keys + [(frame, text)])

    def move(self, index: int, frame: int) -> None:
        frame = self._frame(frame)
        old, text = self.keys[self._index(index)]
        if frame != old and any(f == frame for f, _ in self.keys):
            raise OohmgError(f"frame {frame} already has a key")
        self.keys[index] = (frame, text)
        self.keys.sort()

    def delete(self, index: int) -> None:
        del self.keys[self._index(index)]

    def _index(self, index) -> int:
        if not isinstance(index, int) or not 0 <= index < len(self.keys):
            raise OohmgError(f"no key number {index!r}: there are {len(self.keys)}")
        return index

    def html(self, width: int = 520) -> str:
        """The keys as markers on a bar of ``T`` frames (what the user sees of the timeline)."""
        marks = "".join(
            f'<div title="{html.escape(t)}" style="position:absolute;left:{int(f / max(1, self.T - 1) * (width - 12))}px;'
            f'top:2px;width:12px;height:16px;background:{viz.LEFT_COLOUR};border-radius:3px"></div>'
            f'<div style="position:absolute;left:{int(f / max(1, self.T - 1) * (width - 12))}px;top:20px;'
            f'font-size:10px">{f}</div>' for f, t in self.keys)
        return (f'<div class="oohmg-timeline" style="position:relative;width:{width}px;height:34px;'
                f'background:#e8e4dc;border-radius:4px">{marks}</div>')


class Playground(StaticFallback, W.VBox):
    """Notebook 07's widget. ``models``: a :class:`Models` (default the shipped ones); ``text``: the first
    text, posed at once (``None``: nothing until the user types); ``export_dir``: where BVH / GLB files go
    (default a fresh temporary folder; the download links carry the bytes anyway).

    Exposed for tests: ``text_box``, ``pose_button``, ``viewers`` / ``captions`` (per method), ``status``,
    ``poses`` / ``scores`` (the last text's), ``timings_ms``, ``timeline``, ``key_frame`` / ``key_text`` /
    ``key_list`` and their buttons, ``motion``, ``player``, ``downloads``.
    """

    def __init__(self, models: Models | None = None, text: str | None = "a person kicking forward",
                 keys=DEFAULT_KEYS, T: int = 60, export_dir=None, viewer_size: int = 230, **kwargs):
        self.models = models or Models.load()
        self.export_dir = Path(export_dir) if export_dir else Path(tempfile.mkdtemp(prefix="oohmg_playground_"))
        self.poses: dict[str, torch.Tensor] = {}
        self.scores: dict[str, float] = {}
        self.timings_ms: dict[str, float] = {}
        self.motion = None
        self.last_text = None

        # --- poses: one text box, one viewer per method
        self.text_box = W.Text(value=text or "", placeholder="type any text, then Enter",
                               layout=W.Layout(width="460px"), continuous_update=False)
        self.pose_button = W.Button(description="pose", button_style="primary")
        self.status = W.HTML(value="")
        self.viewers = {m: PoseViewer(width=viewer_size, height=viewer_size) for m in self.models.methods}
        self.captions = {m: W.HTML(value=f"<b>{LABELS.get(m, m)}</b>") for m in self.models.methods}
        columns = [W.VBox([self.captions[m], self.viewers[m]]) for m in self.models.methods]
        for m, col in zip(self.models.methods, columns):   # CSS classes: what the browser test finds
            col.add_class(f"oohmg-viewer-{m}")
        self.text_box.add_class("oohmg-playground-text")
        self.text_box.observe(lambda ch: self._safely(self.pose_for_text, ch["new"]), names="value")
        self.pose_button.on_click(lambda _: self._safely(self.pose_for_text, self.text_box.value))

        # --- motion: a keyframe timeline
        self.timeline = Timeline(keys, T)
        self.timeline_view = W.HTML()
        self.key_list = W.Select(rows=4, layout=W.Layout(width="460px"))
        self.key_frame = W.BoundedIntText(value=20, min=0, max=T - 1, description="frame",
                                          layout=W.Layout(width="150px"))
        self.key_text = W.Text(value="a person squatting", placeholder="the key's text", layout=W.Layout(width="300px"))
        self.add_button = W.Button(description="add key")
        self.move_button = W.Button(description="move selected to frame")
        self.delete_button = W.Button(description="delete selected")
        self.motion_button = W.Button(description="make motion", button_style="primary")
        self.progress = W.IntProgress(value=0, min=0, max=3, description="motion", layout=W.Layout(width="300px"))
        self.player_box = W.VBox()
        self.player = None
        self.bvh_button, self.glb_button = W.Button(description="BVH"), W.Button(description="GLB")
        self.downloads = W.HTML()
        self.add_button.on_click(lambda _: self._safely(self.add_key, self.key_frame.value, self.key_text.value))
        self.move_button.on_click(lambda _: self._safely(self.move_key, self.key_list.index, self.key_frame.value))
        self.delete_button.on_click(lambda _: self._safely(self.delete_key, self.key_list.index))
        self.motion_button.on_click(lambda _: self._safely(self.make_motion))
        self.bvh_button.on_click(lambda _: self._safely(self.export, "bvh"))
        self.glb_button.on_click(lambda _: self._safely(self.export, "glb"))
        self._show_keys()

        super().__init__(children=[
            W.HTML("<b>Text → pose</b> (each method; score = the teacher's cosine of the text and the rendered pose)"),
            W.HBox([self.text_box, self.pose_button]), self.status, W.HBox(columns),
            W.HTML("<b>Keyframes → motion</b> (the wordless generator poses each key's text; the motion model "
                   "fills the frames between)"),
            self.timeline_view, self.key_list, W.HBox([self.key_frame, self.key_text, self.add_button]),
            W.HBox([self.move_button, self.delete_button]), W.HBox([self.motion_button, self.progress]),
            self.player_box, W.HBox([W.Label("download:"), self.bvh_button, self.glb_button]), self.downloads,
        ], **kwargs)
        self.add_class("oohmg-playground")
        self.status.add_class("oohmg-playground-status")
        if text:
            self.pose_for_text(text)

    # --- callbacks ---------------------------------------------------------------------------------
    def _safely(self, fn, *args):
        """Run a callback; a mistake the user can act on (an empty text, a taken frame) goes to the status."""
        try:
            return fn(*args)
        except OohmgError as e:
            self.status.value = f'<span style="color:#b00">{html.escape(str(e))}</span>'

    @_threads
    def pose_for_text(self, text: str) -> dict[str, float]:
        """Every method's pose for ``text``, shown in its viewer with its teacher score; fast methods first.
        Returns the scores by method."""
        text = _check_text(text)
        self.last_text, self.poses, self.scores, self.timings_ms = text, {}, {}, {}
        clock = time.perf_counter()
        fast = [m for m in self.models.methods if m not in SLOW]
        slow = [m for m in self.models.methods if m in SLOW]
        for group in (fast, slow):
            if not group:
                continue
            if group is slow:
                self.status.value = (f"⏳ {', '.join(LABELS.get(m, m) for m in slow)}: optimising for this text "
                                     f"(about half a second)…")
            for m in group:
                t0 = time.perf_counter()
                with torch.no_grad() if m not in SLOW else contextlib.nullcontext():
                    self.poses[m] = self.models.methods[m]([text])[0].detach().float()
                self.timings_ms[m] = 1000 * (time.perf_counter() - t0)
            t0 = time.perf_counter()
            s = teacher_scores(self.models.teacher, text, torch.stack([self.poses[m] for m in group]))
            self.timings_ms["score " + "+".join(group)] = 1000 * (time.perf_counter() - t0)
            for m, v in zip(group, s.tolist()):
                self.scores[m] = v
                self.viewers[m].pose = self.poses[m]
                self.captions[m].value = (f"<b>{LABELS.get(m, m)}</b><br>teacher score {v:.3f} · "
                                          f"{self.timings_ms[m]:.0f} ms")
            if group is fast:
                self.timings_ms["first poses shown"] = 1000 * (time.perf_counter() - clock)
        self.timings_ms["total"] = 1000 * (time.perf_counter() - clock)
        best = max(self.scores, key=self.scores.get)
        self.status.value = (f"“{html.escape(text)}”: all {len(self.scores)} poses in "
                             f"{self.timings_ms['total']:.0f} ms (the first {len(fast)} after "
                             f"{self.timings_ms.get('first poses shown', 0):.0f} ms); best teacher score: "
                             f"{LABELS.get(best, best)}")
        return dict(self.scores)

    def _show_keys(self) -> None:
        self.key_list.options = [f"frame {f:3d}: {t}" for f, t in self.timeline.keys]
        self.timeline_view.value = self.timeline.html()

    def add_key(self, frame: int, text: str) -> None:
        self.timeline.add(int(frame), text)
        self._show_keys()

    def move_key(self, index, frame: int) -> None:
        if index is None:
            raise OohmgError("select a key in the list first")
        self.timeline.move(int(index), int(frame))
        self._show_keys()

    def delete_key(self, index) -> None:
        if index is None:
            raise OohmgError("select a key in the list first")
        self.timeline.delete(int(index))
        self._show_keys()

    @_threads
    def make_motion(self):
        """The timeline's keys -> a motion (``text2motion.keys_to_motion``), played in a ``MotionPlayer``."""
        from ..text2motion import keys_to_motion
        if not self.timeline.keys:
            raise OohmgError("add at least one key first")
        t0 = time.perf_counter()
        self.progress.value, self.progress.description = 1, "posing keys"
        self.status.value = f"⏳ making a {self.timeline.T}-frame motion from {len(self.timeline.keys)} keys…"
        self.motion = keys_to_motion(list(self.timeline.keys), T=self.timeline.T,
                                     generator=self.models.wordless.generate, model=self.models.motion_model)
        self.progress.value, self.progress.description = 2, "3D frames"
        old, self.player = self.player, MotionPlayer(self.motion, width=360, height=300)
        self.player_box.children = [self.player]
        if old is not None:
            old.close()
        self.progress.value, self.progress.description = 3, "done"
        self.timings_ms["motion"] = 1000 * (time.perf_counter() - t0)
        self.status.value = (f"motion: {len(self.motion)} frames at {self.motion.fps:g} fps in "
                             f"{self.timings_ms['motion']:.0f} ms; press play")
        self.downloads.value = ""
        return self.motion

    def export(self, fmt: str) -> Path:
        """Write the motion as ``bvh`` or ``glb`` into ``export_dir``; show a download link carrying the bytes."""
        if fmt not in ("bvh", "glb"):
            raise OohmgError(f"export as 'bvh' or 'glb', got {fmt!r}")
        if self.motion is None:
            raise OohmgError("make a motion first")
        path = self.motion.save(self.export_dir / f"playground_motion.{fmt}")
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        self.downloads.value = (f'<a download="{path.name}" href="data:application/octet-stream;base64,{data}">'
                                f'download {path.name}</a> ({path.stat().st_size / 1024:.0f} KB; also saved to '
                                f'<code>{html.escape(str(path))}</code>)')
        return path

    # --- what readers without a front end see ------------------------------------------------------
    def static_figure(self):
        """The last text's poses, one panel per method with its score (``viz.pose_grid``, 3D view, left limbs
        tinted)."""
        if not self.poses:
            return viz.pose_grid(poses=torch.zeros(1, 24, 3), titles=["(no text yet)"], view="3d")
        ms = list(self.poses)
        fig = viz.pose_grid(poses=torch.stack([self.poses[m] for m in ms]), view="3d", mesh=True, left_tint=True,
                            titles=[f"{LABELS.get(m, m)}\nscore {self.scores.get(m, float('nan')):.3f}" for m in ms],
                            panel_size=2.2, legend=False)
        fig.text(0.01, 0.01, "left limbs tinted blue", fontsize=7, color=viz.LEFT_COLOUR)
        return fig

    def __repr__(self) -> str:
        return (f"Playground(text={self.last_text!r}, methods={list(self.models.methods)}, "
                f"keys={self.timeline.keys}): run the notebook to use it")
