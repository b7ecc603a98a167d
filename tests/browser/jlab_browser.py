"""Helpers for tests/test_browser.py: a throw-away JupyterLab server, headless Chromium, canvas pixels.

Nothing here touches the network: the server listens on a free 127.0.0.1 port with a random token, and
Chromium gets no proxy, no component updates, no background requests. Each server gets its own root,
workspace, settings, runtime, config and data directories under a temp dir, so a user's JupyterLab state
can neither leak in nor be written to.
"""
from __future__ import annotations

import io
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np

from oohmg_lite.classroom.widgets import BACKGROUND

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
CHROMIUM = "/usr/bin/chromium"
# WebGL without a GPU: ANGLE on SwiftShader (a CPU Vulkan). Chromium 137+ wants --enable-unsafe-swiftshader
# for that fallback; Playwright adds it by default and headless Chromium 156 came up with WebGL 2 even
# without it, but we ask explicitly so the test depends on neither.
CHROMIUM_ARGS = [
    "--no-sandbox",  # root in a container / user namespace: the setuid sandbox cannot start
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--no-default-browser-check", "--no-proxy-server",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-features=Translate,MediaRouter,OptimizationHints",
]
# The viewers' clear colour: pixels far from it, and coloured (not the grey grid), are the mannequin.
BACKGROUND_RGB = tuple(int(BACKGROUND[i:i + 2], 16) for i in (1, 3, 5))


def ensure_chromium() -> str | None:
    """None once /usr/bin/chromium is there (scripts/ensure_chromium.sh installs it as root), else why not."""
    if os.access(CHROMIUM, os.X_OK):
        return None
    r = subprocess.run(["bash", str(REPO / "scripts" / "ensure_chromium.sh")], capture_output=True, text=True)
    if r.returncode != 0 or not os.access(CHROMIUM, os.X_OK):
        return (r.stderr.strip().splitlines() or ["scripts/ensure_chromium.sh failed"])[-1]
    return None


def sync_playwright_or_skip():
    """Playwright's ``sync_playwright``, or a pytest skip saying what is missing (Playwright, jupyter in the
    venv, Debian's chromium)."""
    import pytest
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the browser test needs Playwright: .venv/bin/pip install playwright "
                    "(its driver is bundled; no `playwright install`: it drives Debian's chromium)")
    if not (VENV_BIN / "jupyter").exists():
        pytest.skip(f"no jupyter in {VENV_BIN}")
    reason = ensure_chromium()
    if reason:
        pytest.skip(f"no /usr/bin/chromium: {reason}")
    return sync_playwright


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_NO_PROXY = urllib.request.build_opener(urllib.request.ProxyHandler({}))


class LabServer:
    """``jupyter lab`` on 127.0.0.1:<free port>, token-protected, no browser, everything in ``tmp``."""

    def __init__(self, tmp: Path, notebooks: list[Path], env: dict | None = None):
        self.tmp = Path(tmp)
        self.root = self.tmp / "root"
        self.root.mkdir(parents=True)
        for nb in notebooks:
            shutil.copy(nb, self.root / nb.name)
        self.port, self.token = free_port(), secrets.token_hex(16)
        self.url = f"http://127.0.0.1:{self.port}"
        settings = self.tmp / "settings"
        # no "Would you like to get news?" toast, no update check: nothing asks for the network
        (settings / "@jupyterlab" / "apputils-extension").mkdir(parents=True)
        (settings / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings").write_text(
            json.dumps({"fetchNews": "false", "checkForUpdates": False}))
        # every cell stays in the DOM (no virtual scrolling), so a canvas never vanishes under the test
        (settings / "@jupyterlab" / "notebook-extension").mkdir(parents=True)
        (settings / "@jupyterlab" / "notebook-extension" / "tracker.jupyterlab-settings").write_text(
            json.dumps({"windowingMode": "none"}))
        self.env = {**os.environ, **(env or {}),
                    "JUPYTER_CONFIG_DIR": str(self.tmp / "config"), "JUPYTER_DATA_DIR": str(self.tmp / "data"),
                    "JUPYTER_RUNTIME_DIR": str(self.tmp / "runtime"), "IPYTHONDIR": str(self.tmp / "ipython"),
                    "JUPYTER_PLATFORM_DIRS": "1", "MPLBACKEND": "Agg", "HF_HUB_OFFLINE": "1",
                    "PYTHONUNBUFFERED": "1"}
        self.cmd = [str(VENV_BIN / "jupyter"), "lab", "--no-browser", "--ip=127.0.0.1", f"--port={self.port}",
                    "--port-retries=0", f"--IdentityProvider.token={self.token}",
                    f"--ServerApp.root_dir={self.root}", f"--LabApp.workspaces_dir={self.tmp / 'workspaces'}",
                    f"--LabApp.user_settings_dir={settings}",
                    # window.jupyterapp: the command registry, the notebook model and its kernel (as Galata)
                    "--LabApp.expose_app_in_browser=True",
                    "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
                    "--LabApp.news_url=", "--LabApp.extension_manager=readonly",
                    "--allow-root",  # CI and the kit's containers run as root
                    "--ServerApp.open_browser=False", "--ServerApp.terminals_enabled=False"]
        self.log_path = self.tmp / "jupyterlab.log"
        self.proc = None

    def __enter__(self) -> "LabServer":
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.cmd, cwd=self.root, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.time() + 60
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"jupyter lab exited with {self.proc.returncode}:\n{self.log()}")
            try:
                with _NO_PROXY.open(f"{self.url}/api/status?token={self.token}", timeout=2) as r:
                    if r.status == 200:
                        return self
            except OSError:
                pass
            time.sleep(0.25)
        self.__exit__(None, None, None)
        raise RuntimeError(f"jupyter lab did not answer on {self.url} within 60 s:\n{self.log()}")

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()  # our own child (its own session): SIGTERM shuts kernels down too
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if getattr(self, "_log", None):
            self._log.close()

    def log(self) -> str:
        try:
            return self.log_path.read_text()[-4000:]
        except OSError:
            return ""

    def lab_url(self, notebook: str) -> str:
        return f"{self.url}/lab/tree/{notebook}?token={self.token}&reset"


# --- the page side: drive the notebook through window.jupyterapp (JupyterLab's own command registry) ------
_JS_NOTEBOOK = """() => {
  const app = window.jupyterapp;
  const nb = app && app.shell.currentWidget;
  return !!(nb && nb.content && nb.sessionContext && nb.sessionContext.session
            && nb.sessionContext.session.kernel && nb.sessionContext.session.kernel.status === 'idle'
            && nb.content.widgets.length > 0);
}"""

_JS_RUN_CELL = """async (i) => {
  const app = window.jupyterapp, nb = app.shell.currentWidget;
  nb.content.activeCellIndex = i;
  await app.commands.execute('notebook:run-cell');
  const cell = nb.content.widgets[i];
  const outs = cell.model.outputs ? cell.model.outputs.toJSON() : [];
  return outs.map(o => o.output_type === 'error' ? {error: o.ename + ': ' + o.evalue + '\\n' + o.traceback.join('\\n')}
                                                : {type: o.output_type, text: o.text || ''});
}"""

_JS_EVAL = """async (expr) => {
  const kernel = window.jupyterapp.shell.currentWidget.sessionContext.session.kernel;
  const fut = kernel.requestExecute({code: '', silent: true, store_history: false,
                                     user_expressions: {v: expr}});
  const reply = await fut.done;
  const v = reply.content.user_expressions.v;
  return v.status === 'ok' ? v.data['text/plain'] : ('ERROR ' + v.ename + ': ' + v.evalue);
}"""


_JS_BUSY = """(seconds) => {
  const kernel = window.jupyterapp.shell.currentWidget.sessionContext.session.kernel;
  kernel.requestExecute({code: 'import time; time.sleep(' + seconds + ')', silent: true, store_history: false});
  return true;
}"""

_JS_KERNEL_STATUS = """() => window.jupyterapp.shell.currentWidget.sessionContext.session.kernel.status"""

# The three.js object behind a widget model: the widget manager from any widget output of the notebook
# (ipywidgets' WidgetRenderer keeps it as `_manager`), then the model's `obj` (pythreejs).
_JS_ANIMATION = """async (modelId) => {
  const nb = window.jupyterapp.shell.currentWidget;
  const stack = [nb.content];
  let manager = null;
  while (stack.length && !manager) {
    const w = stack.pop();
    if (w._manager && w._manager.promise) { manager = await w._manager.promise; break; }
    for (const k of ((w.layout && w.layout.widgets) || [])) stack.push(k);
  }
  if (!manager) return null;
  const action = (await manager.get_model(modelId)).obj;
  const clip = action.getClip();
  const times = clip.tracks.length ? clip.tracks[0].times : [0, 0];
  return {time: action.time, running: action.isRunning(), now: performance.now(), duration: clip.duration,
          tracks: clip.tracks.length, keyframe_dt: times[1] - times[0]};
}"""


def start_busy_kernel(page, seconds: float) -> None:
    """Make the kernel busy for ``seconds`` (a ``time.sleep`` execute request, not awaited)."""
    page.evaluate(_JS_BUSY, float(seconds))


def kernel_status(page) -> str:
    return page.evaluate(_JS_KERNEL_STATUS)


def animation_state(page, model_id: str) -> dict | None:
    """What the browser's three.js ``AnimationAction`` of widget ``model_id`` is doing right now: its
    ``time`` (s), ``running``, ``now`` (page clock, ms), the clip's ``duration``, ``tracks`` and
    ``keyframe_dt`` (s between keyframes)."""
    return page.evaluate(_JS_ANIMATION, model_id)


def wait_notebook(page, timeout_s: float = 60) -> None:
    page.wait_for_function(_JS_NOTEBOOK, timeout=timeout_s * 1000, polling=200)


def run_cell(page, index: int) -> list:
    """Run code cell ``index`` (0-based over all cells) like Shift+Enter; raise with the traceback on error."""
    outs = page.evaluate(_JS_RUN_CELL, index)
    errors = [o["error"] for o in outs if "error" in o]
    if errors:
        raise AssertionError(f"cell {index} raised in the kernel:\n" + "\n".join(errors))
    return outs


def kernel_eval(page, expr: str) -> str:
    """``repr`` of a Python expression in the notebook's kernel (a silent execute, not a cell)."""
    return page.evaluate(_JS_EVAL, expr)


# --- pixels ------------------------------------------------------------------------------------------------
def rgb(png: bytes) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def body_mask(img: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: pixels of the mannequin (any shade): its wood tone, or the blue its left limbs are
    tinted (``viz.tint_left``); not background, not grey grid."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    chroma = img.max(-1) - img.min(-1)
    far = np.abs(img - np.array(BACKGROUND_RGB, np.int16)).sum(-1) > 40
    return far & (chroma > 30) & (((r > g) & (g > b)) | ((b > g) & (g > r)))


def left_tint_mask(img: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the mannequin's pixels in the left limbs' blue tint."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return body_mask(img) & (b > g) & (g > r)


def bbox(mask: np.ndarray):
    """(top, bottom, left, right) rows/cols of the mask's pixels, or None when empty."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    return int(ys.min()), int(ys.max()), int(xs.min()), int(xs.max())


def changed_fraction(a: np.ndarray, b: np.ndarray, tol: int = 24) -> float:
    """Fraction of pixels whose colour moved by more than ``tol`` (sum over RGB)."""
    if a.shape != b.shape:
        return 1.0
    return float((np.abs(a - b).sum(-1) > tol).mean())
