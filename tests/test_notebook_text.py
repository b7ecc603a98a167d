"""What a committed notebook says: no leftover placeholders, no sentence the notebooks once got wrong.

Issue 11 found a draft cell ("BASELINE_...") and several sentences that contradicted the figure beside
them. The placeholders are caught by pattern; the retracted sentences by their wording, so that an edit
that brings one back fails here. Cell sources *and* text outputs are read (a printed "TODO" is as visible).
"""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
PLACEHOLDER = re.compile(r"BASELINE_|\bTODO\b|\bFIXME\b|\bXXX\b|\bTBD\b|lorem ipsum", re.IGNORECASE)
# (notebook prefix, wording) that issue 11 found false next to its own figure.
RETRACTED = [
    ("01", "Note how narrow the range of scores is"),
    ("01", "~13k poses of **one mannequin**"),
    ("03", "barely better than the constant floor"),
    ("03", "once the CLI is wired"),
    ("00", "a left kick becomes a right kick"),
]


def notebook_texts(path: Path) -> list[tuple[str, str]]:
    """``[(where, text)]``: every cell's source and every text output (stream, text/plain, text/markdown,
    text/html), never images."""
    nb = json.loads(path.read_text())
    out = []
    for i, cell in enumerate(nb["cells"]):
        out.append((f"cell {i} source", "".join(cell["source"])))
        for o in cell.get("outputs", []):
            if o.get("output_type") == "stream":
                out.append((f"cell {i} {o['name']}", "".join(o["text"])))
            for mime in ("text/plain", "text/markdown", "text/html"):
                if mime in o.get("data", {}):
                    out.append((f"cell {i} {mime}", "".join(o["data"][mime])))
    return out


def test_the_pattern_catches_placeholders():
    for bad in ("BASELINE_TABLE", "# TODO: explain", "FIXME", "see XXX", "tbd"):
        assert PLACEHOLDER.search(bad), bad
    for fine in ("todos", "XXXL", "a baseline", "Mastodon"):
        assert not PLACEHOLDER.search(fine), fine


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_placeholder_left_in_a_committed_notebook(path):
    found = [(where, m.group(0)) for where, text in notebook_texts(path) for m in PLACEHOLDER.finditer(text)]
    assert not found, f"{path.name}: placeholders {found}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_retracted_sentence_comes_back(path):
    text = "\n".join(t for _, t in notebook_texts(path))
    back = [w for prefix, w in RETRACTED if path.name.startswith(prefix) and w in text]
    assert not back, f"{path.name} says again what issue 11 found wrong: {back}"


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if not p.name.startswith("04")], ids=lambda p: p.name)
def test_notebook_ends_with_exercises_answers_folded_and_a_summary(path):
    nb = json.loads(path.read_text())
    md = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown"]
    tail = "\n".join(md[-4:])
    numbered = re.findall(r"^\s*(\d)\.\s.*(?:predict|Predict)", tail, re.MULTILINE)
    assert 3 <= len(numbered) <= 5, f"{path.name}: want 3-5 numbered 'predict, then run' exercises, got {numbered}"
    assert tail.count("<details>") >= len(numbered), f"{path.name}: every exercise's answer folded in <details>"
    assert any("What you learnt" in m or "Summary" in m for m in md[-4:]), f"{path.name}: no summary at the end"
