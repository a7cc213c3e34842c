"""Scenarios of the runtime benchmark: N drones on a grid, made on the fly."""

from __future__ import annotations

import math
import random

DT = 0.02
GRID_SPACING = 1.5  # m between grid neighbours (>= 1 m, > safe_distance)


def scenario_data(
    n: int, ticks: int, dt: float = DT, seed: int = 0, spacing: float = GRID_SPACING, mode: str = "lockstep"
) -> dict:
    """A coverage scenario of ``n`` drones on a centred grid, random headings, in a room scaled with ``n``.

    The room is a square of side ``max(6, 2 * spacing * cols)`` m (``cols = ceil(sqrt(n))``): the grid takes
    its middle half, so coverage has room to spread. Only fields every version of the scenario format
    knows are set (the rest take their defaults), so the same file runs on the baseline's code too.
    """
    rng = random.Random(1000 * seed + n)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    side = max(6.0, 2.0 * spacing * cols)
    x0 = side / 2 - spacing * (cols - 1) / 2
    y0 = side / 2 - spacing * (rows - 1) / 2
    drones = []
    for k in range(n):
        r, c = divmod(k, cols)
        theta = rng.uniform(-math.pi, math.pi)
        drones.append(
            {"id": k, "pose": [round(x0 + c * spacing, 6), round(y0 + r * spacing, 6), round(theta, 6)]}
        )
    data = {
        "name": f"bench-n{n}",
        "description": f"benchmark: {n} drones on a {cols}x{rows} grid ({spacing} m), random headings, coverage",
        "dt": dt,
        "duration": round(ticks * dt, 9),
        "seed": seed,
        "mode": mode,
        "world": {
            "bounds": [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
            "detection_range": 6.0,
            "stale_after": 0.2,
            "agent_timeout": 2.0,
        },
        "task": {"kind": "coverage", "k_prop": 0.5, "sensing_radius": 3.0, "density": {"kind": "uniform"}},
        "drones": drones,
    }
    return data


def make_scenario(n: int, ticks: int, dt: float = DT, seed: int = 0, spacing: float = GRID_SPACING):
    """:func:`scenario_data` as a validated ``Scenario`` of this tree."""
    from swarm_runtime.scenario import scenario_from_map

    return scenario_from_map(scenario_data(n, ticks, dt, seed, spacing), source="<bench>")


def scenario_toml(n: int, ticks: int, mode: str = "lockstep") -> str:
    """:func:`scenario_data` as TOML text."""
    import tomli_w

    return tomli_w.dumps(scenario_data(n, ticks, mode=mode))
