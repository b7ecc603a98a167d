"""The layout of the package: the method's modules never import what consumes them.

Method modules sit flat in ``oohmg_lite/``; ``oohmg_lite.eval`` (metrics, baselines, ...) and
``oohmg_lite.classroom`` (viz, widgets, study, playground) consume them, and ``eval`` never imports
``classroom``. Checked on the source (every import, including the ones inside functions), so a lazy import
cannot hide a layering slip.
"""
import ast
import re
from pathlib import Path

import pytest

import oohmg_lite

PKG = Path(oohmg_lite.__file__).parent
APP = {"cli.py", "__main__.py", "__init__.py"}  # the command line sits above everything


def imported_modules(path: Path, source: str | None = None) -> set[str]:
    """Absolute names of every module ``path`` imports (``from .x import y`` counts ``x`` and ``x.y``)."""
    package = ".".join(path.relative_to(PKG.parent).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source)):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            mod = ".".join(p for p in (base, node.module) if p)
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def _consumer(name: str, layers) -> bool:
    moved = {f"oohmg_lite.{m}" for m, home in oohmg_lite.MOVED.items() if home in layers}
    return any(name == f"oohmg_lite.{layer}" or name.startswith(f"oohmg_lite.{layer}.") for layer in layers) \
        or name in moved or any(name.startswith(m + ".") for m in moved)


METHOD_MODULES = sorted(p for p in PKG.glob("*.py") if p.name not in APP)


@pytest.mark.parametrize("path", METHOD_MODULES, ids=lambda p: p.stem)
def test_method_modules_import_neither_eval_nor_classroom(path):
    bad = sorted(m for m in imported_modules(path) if _consumer(m, ("eval", "classroom")))
    assert not bad, f"{path.name} imports {bad}: move the helper down into a method module"


@pytest.mark.parametrize("path", sorted((PKG / "eval").glob("*.py")), ids=lambda p: p.stem)
def test_eval_does_not_import_classroom(path):
    bad = sorted(m for m in imported_modules(path) if _consumer(m, ("classroom",)))
    assert not bad, f"eval/{path.name} imports {bad}"


def test_the_check_sees_a_slip():
    """The checker itself: a lazy ``from .classroom import viz`` inside a function, and the old flat
    name ``from . import metrics``, both count."""
    src = "def f():\n    from .classroom import viz\n    from . import metrics\n"
    found = imported_modules(PKG / "probe.py", source=src)
    assert _consumer("oohmg_lite.classroom.viz", ("classroom",)) and "oohmg_lite.classroom.viz" in found
    assert "oohmg_lite.metrics" in found and _consumer("oohmg_lite.metrics", ("eval",))
    assert not _consumer("oohmg_lite.tpa", ("eval", "classroom"))


def test_old_flat_names_still_import():
    from oohmg_lite import baselines, viz  # noqa: F401 (the names notebooks and users had)
    from oohmg_lite.eval.baselines import Matching
    assert baselines.Matching is Matching and viz.__name__ == "oohmg_lite.classroom.viz"
    with pytest.raises(AttributeError):
        oohmg_lite.no_such_module  # noqa: B018


def test_readme_layout_names_every_module():
    readme = (PKG.parent / "README.md").read_text()
    layout = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    modules = {p.stem for p in PKG.rglob("*.py") if p.stem not in {"__init__", "__main__"}}
    missing = sorted(m for m in modules if not re.search(rf"\b{m}\b", layout))
    assert not missing, f"README's Layout section does not name {missing}"
