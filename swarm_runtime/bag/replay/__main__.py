"""``python -m swarm_runtime.bag.replay``: every option, including those ``swarm replay`` may lack."""

from swarm_runtime.bag.replay.command import main

raise SystemExit(main())
