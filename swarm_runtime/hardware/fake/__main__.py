"""``python -m swarm_runtime.hardware.fake SCENARIO --hardware HW [--only ID ...]``: the fake vehicles."""

from .process import main

raise SystemExit(main())
