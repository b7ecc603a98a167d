"""End to end: the 3D widgets draw, orbit, play and follow Python in a real browser.

nbval only runs the kernel side of a notebook; whether the pythreejs canvas draws anything is known only
in a browser. This test starts JupyterLab (free 127.0.0.1 port, token, temp dirs, offline), opens
``tests/browser/widgets_probe.ipynb`` in headless Chromium (Debian's, driven by Playwright, WebGL on
SwiftShader), runs its cells through JupyterLab's own command registry and reads canvas pixels:

1. the ``PoseViewer`` canvas shows the mannequin (pixels of its wood tone);
2. dragging on the canvas orbits the camera (pixels change, the camera position syncs back to Python);
3. ``MotionPlayer``'s Play runs the motion in the browser (the three.js animation's time advances and the
   canvas follows), also while the kernel is busy in a ``time.sleep``, and a 20 fps motion plays at 20 fps;
4. ``viewer.pose = arms up`` run in a cell reaches the canvas (the body's pixel box gets taller).

``OOHMG_PROBE_BREAK=pose|player|fps|orbit`` breaks one link inside the probe's kernel (a monkeypatch in the
notebook, widgets.py untouched) to show that the matching check fails. On a failure (or always, with
``OOHMG_BROWSER_KEEP=1``) the screenshots, the page, the console errors and the server log are kept under
``test-artifacts/browser/<test>/`` and their paths printed.
"""
from __future__ import annotations

import ast
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "browser"))
import jlab_browser as lab  # noqa: E402  (tests/browser/jlab_browser.py)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

HERE = Path(__file__).parent
PROBE = HERE / "browser" / "widgets_probe.ipynb"
ARTEFACTS = HERE.parent / "test-artifacts" / "browser"
# Cell indices in the probe (0 is the markdown cell).
CELL_SETUP, CELL_VIEWER, CELL_PLAYER, CELL_ARMS_UP, CELL_PLAYER20 = 1, 2, 3, 4, 5
# Console errors that are known and harmless: pythreejs 2.4.2's lights (their default `shadow`) under
# ipywidgets 8 log this once per light; the lights still shine.
KNOWN_CONSOLE_ERRORS = [re.compile(r"^Error setting state: t\.on is not a function$")]


class Probe:
    """The live page and what the test saw: screenshots by name, console errors, extension loads."""

    def __init__(self, page, server, shots: Path):
        self.page, self.server, self.shots = page, server, shots
        self.console_errors: list[str] = []
        self.responses: dict[str, int] = {}
        self.saved: list[Path] = []
        self.viewer = page.locator(".probe-viewer canvas")
        self.player = page.locator(".probe-player canvas")
        self.player20 = page.locator(".probe-player20 canvas")

    def shot(self, locator, name: str) -> np.ndarray:
        """Screenshot of one element (what the compositor shows: no WebGL readback needed), as RGB."""
        locator.scroll_into_view_if_needed()
        path = next((p for p in self.saved if p.stem[3:] == name), None)  # polling overwrites: the last shot
        if path is None:
            path = self.shots / f"{len(self.saved):02d}-{name}.png"
            self.saved.append(path)
        png = locator.screenshot(path=str(path), animations="disabled")
        return lab.rgb(png)

    def settle(self, locator, name: str, until=None, timeout_s: float = 15.0) -> np.ndarray:
        """Screenshot once ``until(img)`` holds (if given) and two shots in a row agree (drawn, at rest)."""
        deadline = time.time() + timeout_s
        prev = self.shot(locator, name)
        while time.time() < deadline and until is not None and not until(prev):
            self.page.wait_for_timeout(200)
            prev = self.shot(locator, name)
        while time.time() < deadline:
            self.page.wait_for_timeout(300)
            cur = self.shot(locator, name)
            if lab.changed_fraction(prev, cur) == 0.0:
                return cur
            prev = cur
        return prev

    def keep(self, test_name: str) -> list[Path]:
        """Copy everything seen so far to test-artifacts/browser/<test>/ and return the paths."""
        out = ARTEFACTS / test_name
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        kept = []
        for p in self.saved:
            kept.append(Path(shutil.copy(p, out / p.name)))
        try:
            self.page.screenshot(path=str(out / "page.png"), full_page=True)
            kept.append(out / "page.png")
        except Exception:  # the page may be gone; what was saved before still helps
            pass
        (out / "console-errors.txt").write_text("\n".join(self.console_errors) + "\n")
        (out / "jupyterlab.log").write_text(self.server.log())
        return kept + [out / "console-errors.txt", out / "jupyterlab.log"]


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    sync_playwright = lab.sync_playwright_or_skip()

    tmp = tmp_path_factory.mktemp("browser")
    shots = tmp / "shots"
    shots.mkdir()
    t0 = time.time()
    with lab.LabServer(tmp / "lab", [PROBE]) as server, sync_playwright() as pw:
        t_server = time.time() - t0
        context = pw.chromium.launch_persistent_context(
            str(tmp / "chromium-profile"), executable_path=lab.CHROMIUM, headless=True, args=lab.CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 2200}, device_scale_factor=1)
        try:
            page = context.pages[0] if context.pages else context.new_page()
            p = Probe(page, server, shots)
            page.on("console", lambda m: p.console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: p.console_errors.append(f"pageerror: {e}"))
            page.on("response", lambda r: p.responses.__setitem__(r.url, r.status) if "/lab/extensions/" in r.url
                    else None)
            try:
                page.goto(server.lab_url(PROBE.name))
                lab.wait_notebook(page, timeout_s=90)
                t_page = time.time() - t0
                for i in (CELL_SETUP, CELL_VIEWER, CELL_PLAYER, CELL_PLAYER20):
                    lab.run_cell(page, i)
                p.viewer.wait_for(state="visible", timeout=30_000)
                p.player.wait_for(state="visible", timeout=30_000)
                p.player20.wait_for(state="visible", timeout=30_000)
                p.initial_viewer = p.settle(p.viewer, "viewer-initial", until=_has_body)
                p.initial_player = p.settle(p.player, "player-initial", until=_has_body)
            except Exception:
                print("\nbrowser probe setup failed; artefacts:\n  " + "\n  ".join(map(str, p.keep("setup"))))
                raise
            print(f"\n[browser] server {t_server:.1f} s, notebook open + kernel idle {t_page:.1f} s, "
                  f"cells run {time.time() - t0:.1f} s; {page.evaluate('navigator.userAgent')}")
            yield p
            if os.environ.get("OOHMG_BROWSER_KEEP") == "1":  # keep the screenshots of a passing run too
                print("\n[browser] artefacts:\n  " + "\n  ".join(map(str, p.keep("all"))))
        finally:
            context.close()


def _has_body(img: np.ndarray) -> bool:
    """The mesh's arrays have arrived and been drawn: enough pixels of the mannequin's tone."""
    return lab.body_mask(img).sum() > 2000


def _check(probe, name, fn):
    """Run the assertions in ``fn``; on a failure keep the artefacts under test-artifacts/browser/<name>/."""
    try:
        fn()
    except Exception:
        kept = probe.keep(name)
        print(f"\n[browser] {name} failed; artefacts:\n  " + "\n  ".join(map(str, kept)))
        raise


# --- the checks, in page order: the orbit test moves the viewer's camera, the pose test comes after it -------
def test_extensions_load_and_widgets_render(probe):
    def check():
        config = json.loads(probe.page.evaluate(
            "() => document.getElementById('jupyter-config-data').textContent"))
        fed = {e["name"]: e for e in config.get("federated_extensions", [])}
        assert "jupyter-threejs" in fed, f"pythreejs' labextension is not installed: {sorted(fed)}"
        load = fed["jupyter-threejs"]["load"]  # pythreejs 2.4.2 ships "static\\remoteEntry.<hash>.js"
        entry = load.replace("\\", "/").rsplit("/", 1)[-1]
        got = {u: s for u, s in probe.responses.items() if entry in u and "jupyter-threejs" in u}
        assert got and all(s == 200 for s in got.values()), \
            f"jupyter-threejs remoteEntry ({load!r}) did not load: {got or 'never requested'}"
        print(f"\n[browser] jupyter-threejs load path {load!r} -> {sorted(got.items())}")
        bad = [u for u, s in probe.responses.items() if s >= 400]
        assert not bad, f"labextension files failed to load: {bad}"
        html = probe.page.inner_text(".jp-Notebook")
        assert "Error displaying widget" not in html and "can not be instantiated" not in html, html[-2000:]
        assert probe.viewer.count() == 1 and probe.player.count() == 1
        unknown = [e for e in probe.console_errors if not any(k.match(e) for k in KNOWN_CONSOLE_ERRORS)]
        assert not unknown, f"unexpected console errors: {unknown}"
    _check(probe, "extensions", check)


def test_viewer_draws_the_body(probe):
    def check():
        img = probe.initial_viewer
        mask = lab.body_mask(img)
        bg = (np.abs(img - np.array(lab.BACKGROUND_RGB, np.int16)).sum(-1) <= 12).mean()
        assert bg > 0.4, f"the canvas background is not the viewer's ({bg:.0%} background pixels): no WebGL?"
        assert mask.sum() > 2000, f"only {mask.sum()} mannequin-tone pixels on the PoseViewer canvas"
        top, bottom, left, right = lab.bbox(mask)
        # The probe shows the T-pose: about as wide (arms out) as tall, and most of the canvas height.
        assert bottom - top > 0.5 * img.shape[0] and 0.6 < (right - left) / (bottom - top) < 1.4, \
            f"the body's pixel box {(top, bottom, left, right)} is not a standing T-pose"
        assert lab.body_mask(probe.initial_player).sum() > 2000, "the MotionPlayer canvas shows no body"
        # Issue 11: the left limbs are tinted in the 3D views too: some of the body, far from all of it.
        tinted = lab.left_tint_mask(img).sum() / mask.sum()
        assert 0.05 < tinted < 0.5, f"{tinted:.0%} of the body's pixels carry the left-limb tint"
    _check(probe, "viewer_draws", check)


def test_viewer_frames_the_whole_body(probe):
    top, bottom, left, right = lab.bbox(lab.body_mask(probe.initial_viewer))
    h, w = probe.initial_viewer.shape[:2]
    assert top > 0.03 * h and bottom < 0.97 * h, f"the body's pixel box {(top, bottom)} touches the canvas edge"


def test_drag_orbits_the_camera(probe):
    def check():
        before = lab.kernel_eval(probe.page, "tuple(round(float(x), 3) for x in viewer.camera.position)")
        probe.viewer.scroll_into_view_if_needed()
        box = probe.viewer.bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        probe.page.mouse.move(x, y)
        probe.page.mouse.down()
        for k in range(1, 11):  # ~120 px to the right: about a quarter turn around the body
            probe.page.mouse.move(x + 12 * k, y, steps=2)
        probe.page.mouse.up()
        after_img = probe.settle(probe.viewer, "viewer-orbited", timeout_s=8,
                                 until=lambda img: lab.changed_fraction(probe.initial_viewer, img) > 0.05)
        changed = lab.changed_fraction(probe.initial_viewer, after_img)
        assert changed > 0.05, f"dragging changed only {changed:.1%} of the canvas: the camera did not orbit"
        assert lab.body_mask(after_img).sum() > 2000, "the body left the view after orbiting"
        deadline = time.time() + 5
        while True:  # the controls sync the camera back to Python at the end of the drag
            after = lab.kernel_eval(probe.page, "tuple(round(float(x), 3) for x in viewer.camera.position)")
            moved = np.linalg.norm(np.subtract(ast.literal_eval(after), ast.literal_eval(before)))
            if moved > 0.5 or time.time() > deadline:
                break
            probe.page.wait_for_timeout(200)
        assert moved > 0.5, f"camera position in Python {before} -> {after}: the orbit was not synced back"
        probe.orbited_viewer = after_img
    _check(probe, "drag_orbits", check)


def _frames_per_second(a: dict, b: dict) -> float:
    """Motion frames (keyframes) shown per second of the page clock between two readings (one wrap of the
    loop allowed)."""
    dt = b["time"] - a["time"]
    if dt < 0:
        dt += a["duration"]
    return dt / a["keyframe_dt"] / ((b["now"] - a["now"]) / 1000)


def test_play_advances_frames(probe):
    def check():
        page = probe.page
        assert lab.kernel_eval(page, "player.frame") == "0"
        mid = ast.literal_eval(lab.kernel_eval(page, "player.action.model_id"))
        assert lab.animation_state(page, mid)["running"] is False
        page.locator(".probe-player .widget-play button").first.click()  # the play button
        a = lab.animation_state(page, mid)
        changes = []
        t0 = time.time()
        while time.time() - t0 < 8 and len(changes) < 3:  # SwiftShader: a screenshot takes ~0.5-2 s here
            img = probe.shot(probe.player, "player-playing")
            changes.append(lab.changed_fraction(probe.initial_player, img))
            if max(changes) > 0.01:
                break
        b = lab.animation_state(page, mid)
        page.locator(".probe-player .widget-play button").nth(1).click()  # pause: the time syncs back
        assert a["running"] and b["tracks"] == 48, f"the animation did not start: {a}, {b}"
        assert b["time"] != a["time"], f"the animation's time did not advance while playing: {a} -> {b}"
        assert max(changes) > 0.01, \
            f"the canvas did not follow the frames: at most {max(changes):.2%} of its pixels changed"
        deadline = time.time() + 15  # the sync is a kernel round trip: seconds on two busy cores (once > 5 s)
        while int(lab.kernel_eval(page, "player.frame")) == 0 and time.time() < deadline:
            page.wait_for_timeout(200)
        assert int(lab.kernel_eval(page, "player.frame")) > 0, "pausing did not bring the frame back to Python"
    _check(probe, "play_advances", check)


def test_plays_while_the_kernel_is_busy_at_the_motions_fps(probe):
    """A 20 fps motion: its clip's keyframes are 1/20 s apart and the browser shows 20 frames a second
    (within 10 %), while the kernel sleeps; the canvas keeps changing meanwhile."""
    def check():
        page = probe.page
        mid = ast.literal_eval(lab.kernel_eval(page, "player20.action.model_id"))
        assert lab.kernel_eval(page, "player20.fps") == "20.0"
        page.locator(".probe-player20 .widget-play button").first.click()
        page.wait_for_timeout(300)
        lab.start_busy_kernel(page, 8)
        page.wait_for_timeout(300)
        assert lab.kernel_status(page) == "busy"
        a = lab.animation_state(page, mid)
        shot_a = probe.shot(probe.player20, "player20-busy-a")
        page.wait_for_timeout(2500)
        b = lab.animation_state(page, mid)
        shot_b = probe.shot(probe.player20, "player20-busy-b")
        busy = lab.kernel_status(page)
        page.locator(".probe-player20 .widget-play button").nth(1).click()
        assert busy == "busy", "the kernel finished its sleep before the second reading"
        assert abs(a["keyframe_dt"] - 1 / 20) < 1e-4, f"keyframes {a['keyframe_dt']:.4f} s apart, not 1/20 s"
        fps = _frames_per_second(a, b)
        print(f"\n[browser] 20 fps motion played at {fps:.1f} frames/s while the kernel slept")
        assert 18 <= fps <= 22, f"the 20 fps motion played at {fps:.1f} frames/s"
        changed = lab.changed_fraction(shot_a, shot_b)
        assert changed > 0.01, f"the canvas changed only {changed:.2%} while the kernel was busy"
        deadline = time.time() + 15
        while lab.kernel_status(page) != "idle" and time.time() < deadline:
            page.wait_for_timeout(250)
    _check(probe, "plays_while_busy", check)


def test_python_pose_reaches_the_canvas(probe):
    def check():
        before = getattr(probe, "orbited_viewer", None)
        if before is None:
            before = probe.settle(probe.viewer, "viewer-before-pose")
        lab.run_cell(probe.page, CELL_ARMS_UP)
        after = probe.settle(probe.viewer, "viewer-arms-up", timeout_s=8,  # the arrays travel after the reply
                             until=lambda img: lab.changed_fraction(before, img) > 0.005)
        b0, b1 = lab.bbox(lab.body_mask(before)), lab.bbox(lab.body_mask(after))
        h0, h1 = b0[1] - b0[0], b1[1] - b1[0]
        changed = lab.changed_fraction(before, after)
        assert changed > 0.005, f"viewer.pose = arms_up changed only {changed:.2%} of the canvas"
        assert h1 > 1.12 * h0, f"arms up should make the body's pixel box taller: {h0} px -> {h1} px"
    _check(probe, "pose_reaches_canvas", check)
