"""What the sensor model did to a run: the measurement errors it injected, and whether they explain a collision.

Read from a run's detections (what each drone was sent) and its world states (the truth): works alike on a
recording (:class:`~swarm_runtime.bag.recording.Recording`) and on the in-process engine's
:class:`~swarm_runtime.sweep.engine.InMemoryRun`. For every detection delivered at tick t from a frame
captured at tick c (``captured``, else t), of neighbour j by drone i:

- the **measurement error** is the measured body-frame position minus the true one at capture,
  ``world_to_body(pose_i(c), p_j(c))``: what the sensor's noise did (range and bearing errors separately);
- the **error now** is the measured position minus the true one at t, ``world_to_body(pose_i(t), p_j(t))``:
  noise plus what the latency and the frame period cost.

A **collision** is a pair closer than ``cbf.safe_distance`` (as ``swarm run``'s summary counts them). It is
**beyond the bound** when, in the ``window_s`` seconds up to the first tick the pair came that close, some
measurement one of the two made of the other had a measurement error larger than the error bound the
controller assumed, ``epsilon0 + epsilon1 * r`` (r the true range at capture; the scenario's
``[tracking]`` table's ``epsilon0`` / ``epsilon1``; 0 without one: a controller that assumes exact
measurements is exceeded by any error). Such a collision is a Gaussian tail the error model cannot exclude;
one within the bound is the controller's. ``collision_error_ratio`` is the largest error / bound so seen
(inf for a nonzero error against a zero bound).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_runtime.scenario import Scenario

__all__ = ["SensingErrors", "error_bound", "sensing_errors"]

#: Seconds before a collision in which the pair's measurements are examined.
COLLISION_WINDOW_S = 1.0


@dataclass(frozen=True)
class SensingErrors:
    """The sensing figures of one run (all 0 / None with perfect sensing).

    Attributes
    ----------
    max_range_error : float
        Largest |measured - true| range at capture, m, over every delivered detection (both sensors).
    max_bearing_error_deg : float
        Largest |measured - true| bearing at capture, degrees.
    max_position_error : float
        Largest measurement error (position at capture), m.
    max_error_now : float
        Largest error against the truth at the tick of delivery (noise, latency and frame period), m.
    camera_recall : float or None
        Share of the true camera detections (world/state's edges, every tick) that the drone was sent
        (in the frame it got that tick, however old); None when there were none.
    collisions_beyond_bound : int
        Collisions (pairs) with a measurement error beyond the bound in the window before them.
    collision_error_ratio : float or None
        Largest error / bound over the collisions' windows (None: no collision).
    """

    max_range_error: float = 0.0
    max_bearing_error_deg: float = 0.0
    max_position_error: float = 0.0
    max_error_now: float = 0.0
    camera_recall: float | None = None
    collisions_beyond_bound: int = 0
    collision_error_ratio: float | None = None


def error_bound(scenario: Scenario) -> tuple[float, float]:
    """``(epsilon0, epsilon1)`` of the measurement error bound the scenario's controller assumes (0, 0 if none)."""
    tracking: Any = scenario.to_map().get("tracking", {})
    if not isinstance(tracking, Mapping):
        return 0.0, 0.0
    return float(tracking.get("epsilon0", 0.0)), float(tracking.get("epsilon1", 0.0))


def _body(pose: tuple[float, float, float], x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = x - pose[0], y - pose[1]
    return c * dx + s * dy, -s * dx + c * dy


def _framed(poses: dict[int, tuple[float, float, float]]) -> dict[int, tuple[float, float, float, float]]:
    """Each pose as ``(x, y, cos theta, sin theta)``: what :func:`_body_in` needs, the trig once per pose."""
    return {i: (p[0], p[1], math.cos(p[2]), math.sin(p[2])) for i, p in poses.items()}


def _body_in(frame: tuple[float, float, float, float], x: float, y: float) -> tuple[float, float]:
    """:func:`_body` with the pose's cos and sin given (the same expressions, the same bits)."""
    c, s = frame[2], frame[3]
    dx, dy = x - frame[0], y - frame[1]
    return c * dx + s * dy, -s * dx + c * dy


def _first_close(states: list, poses: dict, D: float) -> dict[tuple[int, int], int]:
    """The first tick each pair came closer than ``D`` (``math.hypot`` of the position difference), by
    ``(tick, i, j)`` as they are found tick by tick. The pairs that cannot be that close are left out
    first, all ticks at once: a squared distance above ``D^2 (1 + 1e-6)`` is a hypot above D whatever
    the last bits (both are within a few ulps); only the others get the exact test."""
    first: dict[tuple[int, int], int] = {}
    ids = sorted(poses[states[0].tick]) if states else []
    if any(sorted(poses[st.tick]) != ids for st in states):  # drones come and go: the plain walk
        for st in states:
            p = poses[st.tick]
            order = sorted(p)
            for a, i in enumerate(order):
                for j in order[a + 1 :]:
                    if (i, j) not in first and math.hypot(p[i][0] - p[j][0], p[i][1] - p[j][1]) < D:
                        first[i, j] = st.tick
        return first
    if len(ids) < 2:
        return first
    xy = np.array([[poses[st.tick][i][:2] for i in ids] for st in states], dtype=float)  # (T, N, 2)
    a_idx, b_idx = np.triu_indices(len(ids), 1)  # the pairs in the walk's order (a, then b)
    d = xy[:, a_idx, :] - xy[:, b_idx, :]
    near = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= D * D * (1.0 + 1e-6)  # (T, pairs)
    found = []
    for k in np.flatnonzero(near.any(axis=0)):
        i, j = ids[a_idx[k]], ids[b_idx[k]]
        for t in np.flatnonzero(near[:, k]):
            tick = states[t].tick
            p = poses[tick]
            if math.hypot(p[i][0] - p[j][0], p[i][1] - p[j][1]) < D:
                found.append((t, int(k), tick, i, j))
                break
    for _, _, tick, i, j in sorted(found):  # the walk's order: by tick, then pair
        first[i, j] = tick
    return first


def _bearing_error(meas: tuple[float, float], true: tuple[float, float]) -> float:
    return abs(math.remainder(math.atan2(meas[1], meas[0]) - math.atan2(true[1], true[0]), 2.0 * math.pi))


def sensing_errors(
    rec: Any,
    scenario: Scenario,
    *,
    window_s: float = COLLISION_WINDOW_S,
    bound: tuple[float, float] | None = None,
) -> SensingErrors:
    """The sensing figures of a run (see the module docstring).

    Parameters
    ----------
    rec : Recording or InMemoryRun
        The run: its ``world_states()`` and ``detections()``.
    scenario : Scenario
        The scenario that ran (``sensor``, ``cbf.safe_distance``, ``[tracking]``'s error bound).
    window_s : float
        How long before a collision the pair's measurements are examined, s.
    bound : (float, float), optional
        ``(epsilon0, epsilon1)``; default :func:`error_bound` of the scenario.

    Returns
    -------
    SensingErrors
    """
    states = rec.world_states()
    if scenario.sensor is None:  # perfect sensing: what was sent is the truth
        return SensingErrors(camera_recall=1.0 if any(st.edges for st in states) else None)
    poses = {st.tick: {int(r[0]): (r[1], r[2], r[3]) for r in st.poses} for st in states}
    edges = {st.tick: {(int(a), int(b)) for a, b in st.edges} for st in states}
    eps0, eps1 = error_bound(scenario) if bound is None else bound
    D = scenario.cbf.safe_distance
    # The first tick each pair came closer than D.
    first_close = _first_close(states, poses, D)
    frames: dict[int, dict[int, tuple[float, float, float, float]]] = {}  # per tick, on first use
    window = round(window_s / scenario.dt)
    worst_ratio: dict[tuple[int, int], float] = dict.fromkeys(first_close, 0.0)
    max_r = max_b = max_p = max_now = 0.0
    delivered = 0
    for i, series in rec.detections().items():
        for tick, det in series:
            now = poses.get(tick)
            if now is None:
                continue
            now_f = frames.get(tick)
            if now_f is None:
                now_f = frames[tick] = _framed(now)
            truth = edges[tick]
            delivered += sum(1 for j, _, _ in det.neighbors if (i, j) in truth)
            for points, captured in ((det.neighbors, det.captured), (det.proximity, det.proximity_captured)):
                c = tick if captured is None else captured
                then = poses.get(c)
                if then is None:
                    continue
                then_f = frames.get(c)
                if then_f is None:
                    then_f = frames[c] = _framed(then)
                for j, x, y in points:
                    if j not in then or i not in then:
                        continue
                    tx, ty = _body_in(then_f[i], then[j][0], then[j][1])
                    r_true = math.hypot(tx, ty)
                    err = math.hypot(x - tx, y - ty)
                    max_r = max(max_r, abs(math.hypot(x, y) - r_true))
                    max_b = max(max_b, _bearing_error((x, y), (tx, ty)))
                    max_p = max(max_p, err)
                    nx, ny = _body_in(now_f[i], now[j][0], now[j][1])
                    max_now = max(max_now, math.hypot(x - nx, y - ny))
                    pair = (min(i, j), max(i, j))
                    start = first_close.get(pair)
                    if start is not None and start - window <= tick <= start:
                        bound = eps0 + eps1 * r_true
                        ratio = err / bound if bound > 0 else (math.inf if err > 0 else 0.0)
                        worst_ratio[pair] = max(worst_ratio[pair], ratio)
    true_total = sum(len(e) for e in edges.values())
    return SensingErrors(
        max_range_error=max_r,
        max_bearing_error_deg=math.degrees(max_b),
        max_position_error=max_p,
        max_error_now=max_now,
        camera_recall=delivered / true_total if true_total else None,
        collisions_beyond_bound=sum(1 for r in worst_ratio.values() if r > 1.0),
        collision_error_ratio=max(worst_ratio.values()) if worst_ratio else None,
    )
