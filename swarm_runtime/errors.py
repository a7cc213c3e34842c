"""Exception hierarchy: everything the library raises on purpose derives from :class:`SwarmError`."""

from __future__ import annotations


class SwarmError(Exception):
    """Base class of every error raised on purpose by swarm_runtime."""


class ParameterError(SwarmError, ValueError):
    """A controller or task parameter is out of its valid range."""


class ScenarioError(SwarmError):
    """A scenario file or map is invalid.

    Attributes
    ----------
    field : str
        Dotted path of the offending field, e.g. ``cbf.beta_deg`` or ``drones[2].pose``.
    reason : str
        Why the value was rejected.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class DecodeError(SwarmError):
    """A wire payload does not decode or does not match its message kind.

    Attributes
    ----------
    kind : str
        The message kind that was expected (``detections``, ``cmd``, ...).
    field : str or None
        The offending field, when one can be named.
    reason : str
        What is wrong.
    """

    def __init__(self, kind: str, reason: str, field: str | None = None) -> None:
        self.kind = kind
        self.field = field
        self.reason = reason
        where = f"{kind}.{field}" if field else kind
        super().__init__(f"{where}: {reason}")


class RecordingError(SwarmError):
    """A file is not a readable swarm recording."""


class TransportError(SwarmError):
    """Zenoh could not be configured or reached."""
