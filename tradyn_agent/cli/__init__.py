"""The ``tradyn`` command: :mod:`.main` builds the parser and dispatches, :mod:`.sweep` holds
``tradyn sweep``, :mod:`.package_data` ``tradyn package-data``. Loads no torch by itself."""

from __future__ import annotations

from tradyn_agent.cli.main import build_parser as build_parser
from tradyn_agent.cli.main import main as main
