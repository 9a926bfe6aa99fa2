"""Fail early, saying which extra to install, where the agent's libraries are missing.

The base install (``pip install tradyn``) is the env alone; ``tradyn[agent]`` adds these.
"""

import importlib.util

AGENT_MODULES = ("torch", "safetensors", "tqdm", "tyro")

_missing = [name for name in AGENT_MODULES if importlib.util.find_spec(name) is None]
if _missing:
    raise ImportError(
        f"tradyn_agent needs {', '.join(_missing)}, which the base install leaves out: "
        'pip install "tradyn[agent]" (on a CPU-only machine install torch first, see docs/installation.md)'
    )
