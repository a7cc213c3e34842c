"""The Zenoh key layout of DESIGN.md: the only module that spells a key."""

from __future__ import annotations

import re

PREFIX = "swarm"

_RUN_ID = re.compile(r"[A-Za-z0-9_\-]+", re.ASCII)


def check_run_id(run: str) -> str:
    """Return ``run`` if it is a valid run id (letters, digits, ``_`` and ``-``), else raise ValueError."""
    if not isinstance(run, str) or not _RUN_ID.fullmatch(run):
        raise ValueError(f"invalid run id {run!r}: use letters, digits, '_' and '-'")
    return run


def run_root(run: str) -> str:
    """``swarm/<run>``."""
    return f"{PREFIX}/{run}"


def run_all(run: str) -> str:
    """``swarm/<run>/**``: everything of one run (what the recorder subscribes to)."""
    return f"{PREFIX}/{run}/**"


def config(run: str) -> str:
    """``swarm/<run>/config``: the scenario as a map (published and queryable)."""
    return f"{PREFIX}/{run}/config"


def config_any() -> str:
    """``swarm/*/config``: finds the run served at an endpoint."""
    return f"{PREFIX}/*/config"


def world_state(run: str) -> str:
    """``swarm/<run>/world/state``: ground truth of each tick."""
    return f"{PREFIX}/{run}/world/state"


def world_events(run: str) -> str:
    """``swarm/<run>/world/events``: hardware mode, the safety supervisor's decisions."""
    return f"{PREFIX}/{run}/world/events"


def world_poses(run: str) -> str:
    """``swarm/<run>/world/poses``: hardware mode, the raw poses as received (source, age)."""
    return f"{PREFIX}/{run}/world/poses"


def world_vehicles(run: str) -> str:
    """``swarm/<run>/world/vehicles``: hardware mode, what each vehicle reports and what left for it
    (world -> recorder, monitors; only the world may put it)."""
    return f"{PREFIX}/{run}/world/vehicles"


def world_ctl(run: str) -> str:
    """``swarm/<run>/world/ctl``: hardware mode, operator -> world (stop, estop); only the operator may put."""
    return f"{PREFIX}/{run}/world/ctl"


def world_initial(run: str) -> str:
    """``swarm/<run>/world/initial``: the world's queryable (never published, so never recorded) that
    answers with tick 0's ``world/state`` once the run has started: the run's initial poses and edges,
    for a client that joins mid-run."""
    return f"{PREFIX}/{run}/world/initial"


def world_alive(run: str) -> str:
    """Liveliness token of the world server."""
    return f"{PREFIX}/{run}/world/alive"


def recorder_alive(run: str) -> str:
    """Liveliness token of the recorder."""
    return f"{PREFIX}/{run}/recorder/alive"


def drone_root(run: str, drone_id: int) -> str:
    """``swarm/<run>/drone/<id>``."""
    return f"{PREFIX}/{run}/drone/{int(drone_id)}"


def detections(run: str, drone_id: int) -> str:
    """``swarm/<run>/drone/<id>/detections``: world -> agent."""
    return f"{drone_root(run, drone_id)}/detections"


def detections_all(run: str) -> str:
    """``swarm/<run>/drone/*/detections``."""
    return f"{PREFIX}/{run}/drone/*/detections"


def cmd(run: str, drone_id: int) -> str:
    """``swarm/<run>/drone/<id>/cmd``: agent -> world."""
    return f"{drone_root(run, drone_id)}/cmd"


def cmd_all(run: str) -> str:
    """``swarm/<run>/drone/*/cmd``: what the world subscribes to."""
    return f"{PREFIX}/{run}/drone/*/cmd"


def world_wake(run: str) -> str:
    """``swarm/<run>/drone/wake/cmd``: matches :func:`cmd_all` but no drone's key (ids are integers).

    The world puts on it session-locally (the sample never leaves its process) to wake its main loop
    from a wait on commands: for a deadline, or when an agent comes or goes.
    """
    return f"{PREFIX}/{run}/drone/wake/cmd"


def drone_alive(run: str, drone_id: int) -> str:
    """Liveliness token of agent ``<id>``."""
    return f"{drone_root(run, drone_id)}/alive"


def drone_alive_all(run: str) -> str:
    """``swarm/<run>/drone/*/alive``."""
    return f"{PREFIX}/{run}/drone/*/alive"


# fullmatch, ASCII: no trailing newline, no wildcard or blank run segment, drone ids canonical (0, 1, 17;
# not -1, 007 or non-ASCII digits).
_KEY = re.compile(
    r"swarm/(?P<run>[A-Za-z0-9_\-]+)/(?:(?P<config>config)|world/(?P<world>state|alive|events|poses|vehicles|ctl)|recorder/(?P<rec>alive)"
    r"|drone/(?P<id>0|[1-9][0-9]*)/(?P<leaf>detections|cmd|alive))",
    re.ASCII,
)


def parse(key: str) -> tuple[str, str, int | None]:
    """Split a key into ``(run, kind, drone_id)``.

    ``kind`` is one of ``config``, ``world/state``, ``world/alive``, ``world/events``, ``world/poses``,
    ``world/vehicles``, ``world/ctl``, ``recorder/alive``, ``detections``, ``cmd``, ``drone/alive``; ``drone_id`` is None for non-drone keys.

    Raises
    ------
    ValueError
        If ``key`` is not a key of the layout.
    """
    m = _KEY.fullmatch(str(key))
    if m is None:
        raise ValueError(f"not a swarm key: {key!r}")
    run = m.group("run")
    if m.group("config"):
        return run, "config", None
    if m.group("world"):
        return run, "world/" + m.group("world"), None
    if m.group("rec"):
        return run, "recorder/alive", None
    leaf = m.group("leaf")
    return run, ("drone/alive" if leaf == "alive" else leaf), int(m.group("id"))


def drone_of(key: str) -> int | None:
    """The drone id in ``key`` (its detections, cmd or liveliness token), or None for any other key."""
    try:
        _, _, drone_id = parse(key)
    except ValueError:
        return None
    return drone_id


def message_kind(key: str) -> str | None:
    """The message kind carried on ``key`` (``config``, ``world_state``, ``detections``, ``cmd``,
    ``world_events``, ``world_poses``, ``world_vehicles``, ``world_ctl``), or None."""
    try:
        _, kind, _ = parse(key)
    except ValueError:
        return None
    return {
        "config": "config",
        "world/state": "world_state",
        "detections": "detections",
        "cmd": "cmd",
        "world/events": "world_events",
        "world/poses": "world_poses",
        "world/vehicles": "world_vehicles",
        "world/ctl": "world_ctl",
    }.get(kind)
