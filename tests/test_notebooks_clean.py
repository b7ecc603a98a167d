"""Committed notebooks must be clean: outputs kept, no widget state, no volatile metadata."""
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("clean_notebooks", ROOT / "scripts" / "clean_notebooks.py")
cleaner = importlib.util.module_from_spec(spec)
spec.loader.exec_module(cleaner)
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_notebook_is_clean(path):
    text = path.read_text()
    assert "application/vnd.jupyter.widget-state+json" not in text, "saved widget state"
    assert cleaner.dumps(cleaner.clean(json.loads(text))) == text, \
        f"{path.name} is not clean: run  python scripts/clean_notebooks.py {path.relative_to(ROOT)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_was_run_top_to_bottom_and_ends_with_something_to_change(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert sum(bool(c["outputs"]) for c in code) >= len(code) // 2, "the notebook is committed unexecuted"
    assert all("Traceback" not in json.dumps(c["outputs"]) for c in code), "a cell failed"
    md = [("".join(c["source"])) for c in nb["cells"] if c["cell_type"] == "markdown"]
    assert any("Your turn" in m for m in md[-3:]), "end with something the student can change"


def test_cleaner_removes_widget_state_and_renumbers():
    dirty = {
        "nbformat": 4, "nbformat_minor": 5,
        "metadata": {"kernelspec": {"name": "python3"}, "widgets": {"application/vnd.jupyter.widget-state+json": {}},
                     "language_info": {"name": "python", "version": "3.11.7"}},
        "cells": [{"cell_type": "code", "execution_count": 7, "id": "a", "source": "1",
                   "metadata": {"execution": {"iopub.status.busy": "2026"}, "tags": ["x"]},
                   "outputs": [{"output_type": "execute_result", "execution_count": 7, "data": {}, "metadata": {}}]}],
    }
    out = cleaner.clean(dirty)
    assert "widgets" not in out["metadata"] and out["metadata"]["language_info"] == {"name": "python"}
    assert out["cells"][0]["execution_count"] == 1 and out["cells"][0]["outputs"][0]["execution_count"] == 1
    assert out["cells"][0]["metadata"] == {"tags": ["x"]}
