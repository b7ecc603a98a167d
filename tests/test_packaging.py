"""The setup is part of the product: check that its pieces agree with each other."""
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _norm(req: str) -> str:
    return re.sub(r"\s+", "", req).lower().replace("_", "-")


def test_environment_yml_matches_pyproject():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = {_norm(r) for r in project["dependencies"] + project["optional-dependencies"]["test"]}
    yml = (ROOT / "environment.yml").read_text()
    pip_section = yml.split("- pip:", 1)[1]
    listed = {_norm(m) for m in re.findall(r"^\s+-\s+([^#\n]+?)\s*$", pip_section, re.M)}
    assert wanted == listed, f"only in pyproject: {wanted - listed}; only in environment.yml: {listed - wanted}"


def test_readme_quick_start_is_two_commands_and_ci_runs_the_test_one():
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start.*?```(?:bash|sh)?\n(.*?)```", readme, re.S).group(1)
    commands = [line.split("#")[0].strip() for line in block.splitlines() if line.split("#")[0].strip()]
    assert commands == ["./kit lab", "./kit test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^\./kit test$", ci, re.M)


def test_kit_script_is_valid_bash_and_pins_torch_first():
    kit = (ROOT / "kit").read_text()
    subprocess.run(["bash", "-n", str(ROOT / "kit")], check=True)
    assert 'TORCH_SPEC="torch==2.13.0"' in kit
    assert kit.index('"$TORCH_SPEC"') < kit.index('-e ".[test]"')


def test_kit_setup_is_idempotent():
    # Already set up (we are running inside its venv): a second setup does no pip work and is fast.
    out = subprocess.run(["bash", str(ROOT / "kit"), "setup"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "installing" not in out.stderr, out.stderr


def test_package_imports_without_heavy_modules():
    code = "import oohmg_lite.skeleton, sys; print('pyrender' in sys.modules, 'sentence_transformers' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_kit_lab_serves_the_notebooks():
    """The README's first command: JupyterLab on notebooks/ (here without a browser, on a free port)."""
    import json
    import socket
    import time
    import urllib.request
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(["bash", str(ROOT / "kit"), "lab", "--no-browser", f"--port={port}", "--ip=127.0.0.1",
                             "--IdentityProvider.token=kit-test", "--ServerApp.port_retries=0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline, names = time.time() + 90, None
        while time.time() < deadline and names is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/contents?token=kit-test", timeout=5) as r:
                    names = {c["name"] for c in json.load(r)["content"]}
            except OSError:
                assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
                time.sleep(1)
        assert names is not None, "JupyterLab did not answer within 90 s"
        assert {p.name for p in (ROOT / "notebooks").glob("*.ipynb")} <= names
    finally:
        import os
        import signal
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
