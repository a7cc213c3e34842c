"""swarm_runtime: the FOV CBF topology-preserving coverage controller and the runtime around it.

The math modules (:mod:`frames`, :mod:`cbf`, :mod:`coverage`, :mod:`tasks`) are pure and import neither
Zenoh nor MCAP; :mod:`messages` is the wire format, :mod:`keys` the key layout, :mod:`transport` the
Zenoh configuration and :mod:`recording` the MCAP layer.
"""

from swarm_runtime.errors import (
    DecodeError,
    ParameterError,
    RecordingError,
    ScenarioError,
    SwarmError,
    TransportError,
)

__version__ = "0.1.0"

__all__ = [
    "DecodeError",
    "ParameterError",
    "RecordingError",
    "ScenarioError",
    "SwarmError",
    "TransportError",
    "__version__",
]
