"""``python -m swarm_runtime.cli``: the ``swarm`` command."""

import sys

from swarm_runtime.cli import main

sys.exit(main())
