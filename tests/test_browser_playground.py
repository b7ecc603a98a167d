"""The playground of notebook 07 in a real browser: type a text, the 3D canvas changes.

Reuses the browser test's machinery (``tests/browser/jlab_browser.py``: a private JupyterLab, headless
Chromium on SwiftShader, cells run through JupyterLab's command registry, canvas pixels) and its checks
(``test_browser.Probe`` for screenshots and artefacts, ``_has_body``). Opens ``notebooks/07_playground.ipynb``
itself, runs its first two code cells (load the models, make the playground), then types into the
playground's text box like a user and presses Enter.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "browser"))
sys.path.insert(0, str(Path(__file__).parent))
import jlab_browser as lab  # noqa: E402
from test_browser import Probe, _has_body  # noqa: E402  (helpers, not tests: nothing is collected twice)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "07_playground.ipynb"
CELL_LOAD, CELL_PLAYGROUND = 1, 2          # cell indices in notebook 07 (0 is the title)
FIRST_TEXT = "a person kicking forward"    # what cell 2 poses
TYPED = "a deep squat"


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    sync_playwright = lab.sync_playwright_or_skip()
    tmp = tmp_path_factory.mktemp("browser_playground")
    shots = tmp / "shots"
    shots.mkdir()
    with lab.LabServer(tmp / "lab", [NOTEBOOK]) as server, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp / "chromium-profile"), executable_path=lab.CHROMIUM, headless=True, args=lab.CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 2400}, device_scale_factor=1)
        try:
            pg = context.pages[0] if context.pages else context.new_page()
            p = Probe(pg, server, shots)
            p.viewer = pg.locator(".oohmg-viewer-wordless canvas")
            pg.on("console", lambda m: p.console_errors.append(m.text) if m.type == "error" else None)
            try:
                pg.goto(server.lab_url(NOTEBOOK.name))
                lab.wait_notebook(pg, timeout_s=90)
                lab.run_cell(pg, CELL_LOAD)
                lab.run_cell(pg, CELL_PLAYGROUND)
                p.viewer.wait_for(state="visible", timeout=60_000)
                p.initial_viewer = p.settle(p.viewer, "wordless-initial", until=_has_body, timeout_s=30)
            except Exception:
                print("\nplayground browser setup failed; artefacts:\n  " + "\n  ".join(map(str, p.keep("playground-setup"))))
                raise
            yield p
        finally:
            context.close()


def test_typing_a_text_changes_the_canvas(page):
    p = page
    try:
        assert lab.body_mask(p.initial_viewer).sum() > 2000, "the wordless viewer shows no body before typing"
        assert lab.kernel_eval(p.page, "pg.last_text") == repr(FIRST_TEXT)
        box = p.page.locator(".oohmg-playground-text input")
        box.scroll_into_view_if_needed()
        box.fill(TYPED)
        box.press("Enter")                        # continuous_update=False: the text goes to Python on Enter
        deadline = time.time() + 30
        while lab.kernel_eval(p.page, "pg.last_text") != repr(TYPED) and time.time() < deadline:
            p.page.wait_for_timeout(200)
        assert lab.kernel_eval(p.page, "pg.last_text") == repr(TYPED), "the typed text never reached the kernel"
        after = p.settle(p.viewer, "wordless-after-typing", timeout_s=15,
                         until=lambda img: lab.changed_fraction(p.initial_viewer, img) > 0.01)
        changed = lab.changed_fraction(p.initial_viewer, after)
        assert changed > 0.01, f"typing {TYPED!r} changed only {changed:.2%} of the wordless viewer's canvas"
        assert lab.body_mask(after).sum() > 2000, "the body left the canvas"
        status = p.page.locator(".oohmg-playground-status").inner_text()
        assert TYPED in status and "best teacher score" in status, status
    except Exception:
        print("\n[browser] playground failed; artefacts:\n  " + "\n  ".join(map(str, p.keep("playground_typing"))))
        raise
