"""Strip volatile metadata and widget state from notebooks, keeping their outputs.

Usage: python scripts/clean_notebooks.py notebooks/*.ipynb [--check]
With --check nothing is written and the exit status is 1 if any notebook is not clean.
Outputs stay (so notebooks read well on a code host); execution counts are renumbered 1, 2, 3...; removed:
cells' volatile metadata (execution timings, collapsed/scrolled), kernel/language info beyond the name, and the saved
widget state (application/vnd.jupyter.widget-state+json) that ipywidgets writes into notebook metadata.
Widget *views* in outputs are kept: JupyterLab shows the static image/png beside them.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

KEEP_NB_META = {"kernelspec", "language_info"}
KEEP_CELL_META = {"tags", "nbval-ignore-output", "nbval-skip"}


def clean(nb: dict) -> dict:
    meta = {k: v for k, v in nb.get("metadata", {}).items() if k in KEEP_NB_META}
    if "language_info" in meta:
        meta["language_info"] = {"name": meta["language_info"].get("name", "python")}
    nb["metadata"] = meta
    count = 0
    for cell in nb.get("cells", []):
        cell["metadata"] = {k: v for k, v in cell.get("metadata", {}).items() if k in KEEP_CELL_META}
        if cell["cell_type"] == "code":
            # Renumber 1, 2, 3... as a fresh top-to-bottom run does (nbval needs a count on every cell that
            # has outputs; the kernel's own counts change with every re-run).
            count += 1
            cell["execution_count"] = count
            for out in cell.get("outputs", []):
                if "execution_count" in out:
                    out["execution_count"] = count
    return nb


def dumps(nb: dict) -> str:
    return json.dumps(nb, indent=1, ensure_ascii=False, sort_keys=True) + "\n"


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [Path(a) for a in argv if a != "--check"]
    dirty = []
    for p in paths:
        text = p.read_text()
        new = dumps(clean(json.loads(text)))
        if new != text:
            dirty.append(p)
            if not check:
                tmp = p.with_suffix(".ipynb.tmp")
                tmp.write_text(new)
                tmp.replace(p)
    for p in dirty:
        print(("not clean: " if check else "cleaned: ") + str(p))
    return 1 if (check and dirty) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
