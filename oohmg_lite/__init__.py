"""oohmg-lite: a runnable, teachable kit for OOHMG (Lin et al., CVPR 2023), "Being Comes from
Not-being: Open-vocabulary Text-to-Motion Generation with Wordless Training".

Data flows one way: text -> teacher feature -> generator -> prior decoder -> rotations -> skeleton ->
body -> renderer / viewer. Import the module you need (``from oohmg_lite import skeleton``).

Layout: the modules of the method sit flat in this package, one per idea of the paper (``teacher``,
``tpa``, ``text2pose``, ``motion``, ...). What consumes the method sits apart and is never imported by it:
``oohmg_lite.eval`` (metrics, baselines, retrieval, experiments, bench, the held-out suite) and
``oohmg_lite.classroom`` (figures, 3D widgets, the user study, the playground). Their old flat names
still work (``from oohmg_lite import viz`` is ``oohmg_lite.classroom.viz``).
"""
import importlib

from .errors import OohmgError

__version__ = "0.1.0"
__all__ = ["OohmgError", "__version__"]

MOVED = {**{m: "eval" for m in ("metrics", "baselines", "retrieval", "experiments", "bench", "heldout", "methods")},
         **{m: "classroom" for m in ("viz", "widgets", "study", "playground")}}


def __getattr__(name: str):
    """``oohmg_lite.viz`` and ``from oohmg_lite import viz``: the module under its new home (PEP 562)."""
    if name in MOVED:
        return importlib.import_module(f"{__name__}.{MOVED[name]}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
