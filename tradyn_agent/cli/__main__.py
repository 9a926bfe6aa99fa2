"""``python -m tradyn_agent.cli``: the ``tradyn`` command."""

import sys

from tradyn_agent.cli.main import main

sys.exit(main())
