"""What a replay publishes: the keys selected from a recording, and the config it serves."""

from __future__ import annotations

import contextlib
import fnmatch
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from swarm_runtime.bag.recording import Recording
from swarm_runtime.errors import DecodeError, RecordingError, ScenarioError
from swarm_runtime.wire import keys, messages

__all__ = ["ReplayPlan", "is_token_key", "plan_replay"]


def is_token_key(topic: str) -> bool:
    """Whether ``topic`` is a liveliness channel (``.../alive``): it records tokens, not data."""
    try:
        _, kind, _ = keys.parse(topic)
    except ValueError:
        return False
    return kind.endswith("alive")


@dataclass(frozen=True)
class ReplayPlan:
    """What a replay of one recording publishes.

    Attributes
    ----------
    path : Path
        The recording.
    run : str
        Its run id (the keys are replayed as recorded, so the run keeps its id).
    topics : tuple of str
        The keys replayed (selected by the patterns, liveliness channels left out), sorted.
    skipped_tokens : tuple of str
        Liveliness channels of the recording (never replayed).
    count : int
        Messages per pass.
    config_payload : bytes
        What the config queryable answers.
    drones : tuple of int
        The recorded scenario's drone ids.
    """

    path: Path
    run: str
    topics: tuple[str, ...]
    skipped_tokens: tuple[str, ...]
    count: int
    config_payload: bytes
    drones: tuple[int, ...]

    def detection_drones(self) -> tuple[int, ...]:
        """Drones whose detections are replayed."""
        out = []
        for topic in self.topics:
            with contextlib.suppress(ValueError):
                _, kind, drone = keys.parse(topic)
                if kind == "detections" and drone is not None:
                    out.append(drone)
        return tuple(sorted(out))


def plan_replay(rec: Recording, patterns: Iterable[str] | None = None) -> ReplayPlan:
    """Choose what to replay from ``rec``.

    Parameters
    ----------
    rec : Recording
        An open recording.
    patterns : iterable of str, optional
        Glob patterns (:func:`fnmatch.fnmatchcase` on the full key, so ``*`` also matches ``/``); a key
        is replayed if it matches any. None: every key.

    Raises
    ------
    RecordingError
        If the recording has no swarm run, nothing matches, or it holds no usable config or scenario.
    """
    run = rec.run_id
    if run is None:
        raise RecordingError(f"{rec.path}: no swarm/<run>/... topic in this recording: nothing to replay")
    counts = rec.counts
    tokens = tuple(sorted(t for t in counts if is_token_key(t)))
    # An operator's recorded stop / estop is never put again: a replay is not the operator.
    data = sorted(
        t for t in counts if t not in tokens and counts[t] > 0 and keys.message_kind(t) != "world_ctl"
    )
    pats = list(patterns) if patterns is not None else None
    selected = data if pats is None else [t for t in data if any(fnmatch.fnmatchcase(t, p) for p in pats)]
    if not selected:
        shown = ", ".join(data[:8]) + (", ..." if len(data) > 8 else "")
        what = f"no key matches {' '.join(pats)}" if pats is not None else "no data message"
        raise RecordingError(f"{rec.path}: {what} (its keys: {shown or 'none'})")
    config_payload, drones = _config_of(rec, run)
    return ReplayPlan(
        path=rec.path,
        run=run,
        topics=tuple(selected),
        skipped_tokens=tokens,
        count=sum(counts[t] for t in selected),
        config_payload=config_payload,
        drones=drones,
    )


def _config_of(rec: Recording, run: str) -> tuple[bytes, tuple[int, ...]]:
    """The config payload to serve (the recorded message if it is a valid scenario, else the scenario)."""
    from swarm_runtime.scenario import (  # imports the solver stack: only when needed
        scenario_from_map,
        scenario_from_toml,
    )

    for msg in rec.messages(topics=[keys.config(run)]):
        try:
            scenario = scenario_from_map(messages.decode_config(msg.payload), source="<recorded config>")
        except (DecodeError, ScenarioError):
            break
        return bytes(msg.payload), scenario.drone_ids
    if rec.scenario_toml is None:
        raise RecordingError(
            f"{rec.path}: neither a config message nor a scenario: cannot serve the run's config"
        )
    try:
        scenario = scenario_from_toml(rec.scenario_toml, source="<recording>")
    except ScenarioError as exc:
        raise RecordingError(f"{rec.path}: the recorded scenario is invalid: {exc}") from exc
    return messages.encode_config(scenario.to_map()), scenario.drone_ids
