"""The base install is the env alone: no torch in tradyn_env, the extras in pyproject.toml, a fresh venv."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
AGENT_MODULES = ("torch", "safetensors", "tqdm", "tyro")
# Without these modules, as in a venv holding only the base install (None in sys.modules: ImportError).
HIDE_AGENT = f"import sys\nfor m in {AGENT_MODULES!r}:\n    sys.modules[m] = None\n"
DIST = {"PIL": "pillow"}  # import name -> distribution name, where they differ


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _name(requirement: str) -> str:
    for sep in "<>=![; ":
        requirement = requirement.split(sep)[0]
    return requirement.lower()


def _third_party_imports(package: str) -> set[str]:
    names = set()
    for path in (ROOT / package).glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != package}


def test_base_dependencies_are_what_tradyn_env_imports():
    project = _pyproject()["project"]
    base = {_name(r) for r in project["dependencies"]}
    assert base == {DIST.get(n, n) for n in _third_party_imports("tradyn_env")}
    assert not base & set(AGENT_MODULES)
    extras = project["optional-dependencies"]
    # tomli backports tomllib (recipes) to Python 3.10 only
    # tomli: the TOML reader before Python 3.11; tomli-w: writes a recipe changed by --set (imported there only).
    assert {_name(r) for r in extras["agent"]} == set(AGENT_MODULES) | {"tomli", "tomli-w"}
    assert any(r.startswith("tomli") and "python_version < '3.11'" in r for r in extras["agent"])
    for extra in ("dev", "sb3"):
        assert "tradyn[agent]" in extras[extra]
    assert "agent" in extras["all"][0] and "dev" in extras["all"][0]


def test_tradyn_env_runs_without_the_agent_libraries():
    code = HIDE_AGENT + (
        "import gymnasium as gym\n"
        "import tradyn_env, tradyn_env.render, tradyn_env.vector, tradyn_env.wrappers\n"
        "env = gym.make('TerrainUnicycle-v0')\n"
        "env.reset(seed=0)\n"
        "env.step([0.1, 0.0])\n"
        "gym.make('TerrainUnicycleGoal-v0').reset(seed=0)\n"
        "gym.make_vec('TerrainUnicycle-v0', num_envs=2).reset(seed=0)\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_tradyn_agent_without_torch_names_the_extra():
    code = HIDE_AGENT + "import tradyn_agent\n"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError") and 'pip install "tradyn[agent]"' in last, res.stderr


@pytest.mark.skipif(
    os.environ.get("TRADYN_TEST_INSTALL") != "1",
    reason="installs into a fresh venv (about 40 s): set TRADYN_TEST_INSTALL=1 (.ci/run does)",
)
def test_base_install_in_a_fresh_venv(tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)  # a plain venv: none of this machine's packages (torch) are visible
    python = env_dir / "bin" / "python"
    probe = subprocess.run(
        [python, "-m", "pip", "download", "--no-deps", "--dest", tmp_path / "probe", "colorednoise>=2.2"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    if probe.returncode != 0:
        pytest.skip(f"pip cannot reach a package index: {probe.stderr.strip().splitlines()[-1:]}")
    install = subprocess.run(
        [python, "-m", "pip", "install", "--quiet", ROOT], capture_output=True, text=True, timeout=900
    )
    assert install.returncode == 0, install.stderr[-3000:]
    code = (
        "import importlib.util\n"
        "import gymnasium as gym\n"
        "import tradyn_env\n"
        "env = gym.make('TerrainUnicycle-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "env.step(env.action_space.sample())\n"
        "print(obs.shape, [importlib.util.find_spec(m) is None for m in ('torch', 'safetensors', 'tqdm', 'tyro')])\n"
    )
    run = subprocess.run([python, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "(10,) [True, True, True, True]"
    # The wheel holds the packages and their shipped models only: the recipes' extra seeds and other
    # results under benchmarks/ stay in the repository.
    listing = "import importlib.metadata as m\nprint('\\n'.join(str(f) for f in m.files('tradyn')))\n"
    files = subprocess.run([python, "-c", listing], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert files.returncode == 0, files.stderr
    installed = files.stdout.splitlines()
    assert not [f for f in installed if f.split("/")[0] in ("benchmarks", "tests", "docs")]
    shipped = sorted(
        f"tradyn_agent/model/pretrained/{p.name}"
        for p in (ROOT / "tradyn_agent/model/pretrained").glob("*.safetensors")
    )
    assert sorted(f for f in installed if f.endswith(".safetensors")) == shipped
    agent = subprocess.run([python, "-c", "import tradyn_agent"], cwd=tmp_path, capture_output=True, text=True)
    assert 'pip install "tradyn[agent]"' in agent.stderr
    # docs/benchmark-your-agent.md's torch-free path: a heuristic beside the published table
    page = (ROOT / "docs" / "benchmark-your-agent.md").read_text()
    (code,) = [b for b in re.findall(r"^```python\n(.*?)^```", page, re.MULTILINE | re.DOTALL) if "def heuristic" in b]
    bench = subprocess.run([python, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert bench.returncode == 0, bench.stderr
    assert "| **heuristic** | 1 |" in bench.stdout and "| MPC +T+C | 1 |" in bench.stdout
    assert "normalised score:" in bench.stdout
