"""What the safety supervisor decides, as values: per drone an :class:`Action`, per decision a
:class:`SupervisorEvent`, per tick a :class:`Decision`; and what it is given of each drone's agent
(:class:`CommandInput`). Pure data, shared by :mod:`.supervisor` and the plant that carries it out."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ACTIONS",
    "EVENT_KINDS",
    "HOVER",
    "NOTHING",
    "PHASES",
    "REQUESTS",
    "STATES",
    "Action",
    "Command3",
    "CommandInput",
    "Decision",
    "SupervisorEvent",
]

Command3 = tuple[float, float, float]

PHASES = ("preflight", "takeoff", "run", "land", "done")
#: A drone's state: on the ground, holding position, flying on its agent's commands, being landed, motors
#: off, or ``lost``: out of the run because its vehicle decided for itself (a pilot, its own failsafe),
#: sent nothing more.
STATES = ("landed", "hovering", "flying", "landing", "stopped", "lost")
#: What a drone is sent this tick: nothing, the takeoff, a velocity, hover (a zero-velocity setpoint,
#: streamed), land, motors off, or ``release`` (stop streaming to it: its vehicle has it).
ACTIONS = ("none", "takeoff", "velocity", "hover", "land", "estop", "release")
#: Event kinds: a phase change, a drone told to land / hover / stop and why, a landing confirmed, a
#: command refused, an operator request, a preflight fault, something a vehicle did or reported on its own
#: (``vehicle``), and the vehicles' answers to an operator request (``ack``: the drones that acknowledged;
#: ``nack``: those that did not, and why).
EVENT_KINDS = ("phase", "land", "hold", "landed", "estop", "reject", "request", "preflight", "vehicle", "ack",
               "nack")  # fmt: skip
#: Operator requests.
REQUESTS = ("stop", "estop")


@dataclass(frozen=True)
class Action:
    """What one drone is sent this tick: ``kind`` in :data:`ACTIONS`; ``u`` the body-frame velocity
    (vx, vy, omega) of a ``velocity``."""

    kind: str
    u: Command3 = (0.0, 0.0, 0.0)


NOTHING = Action("none")
HOVER = Action("hover")


@dataclass(frozen=True)
class SupervisorEvent:
    """One decision of the supervisor.

    Attributes
    ----------
    kind : str
        One of :data:`EVENT_KINDS`.
    phase : str
        The phase after the decision.
    drones : tuple of int
        The drones it concerns (empty: the flight as a whole).
    reason : str
        Why, in words (with the figures that decided it). An ``ack`` / ``nack`` reason starts with the
        request (``"estop: ..."``).
    """

    kind: str
    phase: str
    drones: tuple[int, ...]
    reason: str


@dataclass(frozen=True)
class CommandInput:
    """A drone's newest command as the world holds it: ``u`` and its age, s (counted from the detections
    it answers); None when its agent has sent none yet."""

    u: Command3
    age: float


@dataclass(frozen=True)
class Decision:
    """The supervisor's answer for one tick.

    Attributes
    ----------
    phase : str
        The phase after this tick.
    actions : dict of int to Action
        What to send each drone now.
    events : tuple of SupervisorEvent
        The decisions taken this tick, in order.
    states : dict of int to str
        Each drone's state after this tick.
    waiting : bool
        An operator's request still waits for its vehicles' answers (the world ticks on until they come).
    """

    phase: str
    actions: dict[int, Action]
    events: tuple[SupervisorEvent, ...]
    states: dict[int, str]
    waiting: bool = False

    @property
    def done(self) -> bool:
        """True once the flight is over (everyone landed, stopped or lost, or it never started) and no
        operator request waits for its vehicles' answers."""
        return self.phase == "done" and not self.waiting
