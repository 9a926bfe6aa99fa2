"""The package layout: re-exports that resolve, packages that load torch only on use, and an
import-linter layer for every subpackage."""

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from tradyn_agent.training.recipes.spec import tomllib  # tomli on Python 3.10

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "tradyn_agent"


@pytest.mark.parametrize(
    "package", ["tradyn_agent", "tradyn_agent.model", "tradyn_agent.planning", "tradyn_agent.evaluation"]
)
def test_every_re_exported_name_resolves(package):
    module = importlib.import_module(package)
    assert module.__all__, package
    for name in module.__all__:
        assert getattr(module, name) is not None
    assert set(module.__all__) <= set(dir(module))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        module.no_such_name  # noqa: B018


def test_packages_and_torch_free_modules_load_no_torch():
    modules = [
        "tradyn_agent",
        "tradyn_agent.cli",
        "tradyn_agent.cli.configured",
        "tradyn_agent.configs",
        "tradyn_agent.model",
        "tradyn_agent.model.modelfile",
        "tradyn_agent.planning",
        "tradyn_agent.planning.envaccess",
        "tradyn_agent.evaluation",
        "tradyn_agent.training.recipes",
        "tradyn_agent.sweeps",
        "tradyn_agent.infra.tables",
        "tradyn_agent.infra.provenance",
    ]
    code = f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\nprint('torch' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


def test_the_layers_contract_names_every_subpackage_and_module():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in config if c.get("type") == "layers" and "containers" not in c)["layers"]
    named = {part.strip() for layer in layers for part in layer.split("|")}
    children = {
        f"tradyn_agent.{p.stem if p.is_file() else p.name}"
        for p in PACKAGE.iterdir()
        if (p.is_file() and p.suffix == ".py" and p.name != "__init__.py") or (p / "__init__.py").exists()
    }
    assert children == named
