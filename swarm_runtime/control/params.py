"""The parameters of the FOV CBF (:class:`CbfParams`), on their own so that every control module can read
them without importing the solver (re-exported by :mod:`swarm_runtime.control.cbf`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_runtime.errors import ParameterError

__all__ = ["DYNAMICS", "NEIGHBOR_MODELS", "RELAXATIONS", "CbfParams"]

#: The relaxations of an infeasible hard QP (:class:`CbfParams` ``relaxation``; DESIGN.md).
RELAXATIONS = ("safety-first", "uniform", "fewest-edges")
#: The neighbour models of the FOV and range rows (:class:`CbfParams` ``neighbor_model``; DESIGN.md).
NEIGHBOR_MODELS = ("worst-case", "estimated")
#: The controller's models of its own plant (:class:`CbfParams` ``dynamics``; docs/explanation/dynamics-rows.md).
DYNAMICS = ("kinematic", "lag")


@dataclass(frozen=True)
class CbfParams:
    """Parameters of the FOV CBF; the defaults are the paper's experimental values (Sec. VI-A).

    Parameters
    ----------
    beta_deg : float
        Field-of-view angle beta, degrees, in (0, 180).
    safe_distance : float
        Minimum distance D between drones, m (> 0).
    v_max : float
        Speed bound of every drone, m/s: the worst-case speed of a neighbour and the own planar speed limit.
    omega_max : float
        Bound on the own yaw rate |omega|, rad/s.
    gamma_f : float
        Gain of the FOV rows, alpha = gamma_f h^3 (eq. 5).
    gamma_s : float
        Gain of the distance row, alpha = gamma_s h (eq. 5).
    max_neighbors : int
        At most this many neighbours (lowest margin first) enter the QP.
    H : tuple of 3 floats
        Diagonal of the cost matrix of eq. (4), on (vx, vy, omega).
    speed_polygon_sides : int
        Sides of the regular polygon inscribed in the disc of radius v_max that bounds the planar speed.
    max_proximity : int
        At most this many drones sensed by the all-round proximity sensor (and not already in the QP as FOV
        neighbours) get a distance row, lowest h3 first.
    relaxation : str
        What gives way when the hard QP is infeasible: ``"safety-first"`` (the distance rows as little as
        the speed limits allow, then the visibility rows by one least amount), ``"uniform"`` (every CBF
        row by one least amount) or ``"fewest-edges"`` (the distance rows as in safety-first, then each
        visibility row by its own slack, least in sum: a few rows give way, not all of them).
    range_row : bool
        Give every FOV neighbour in the QP a fourth, visibility row ``h4 = R^2 - x^2 - y^2 >= 0`` that keeps
        it within the camera's ``detection_range`` R (off: the paper, which has none).
    gamma_r : float
        Gain of the range row, alpha = gamma_r h4 (linear class-K).
    detection_range : float
        The camera's range R, m (the scenario's ``world.detection_range``); read only by the range row.
    neighbor_model : str
        ``"worst-case"`` (the paper: every neighbour moves towards the nearest border at ``v_max``) or
        ``"estimated"``: the FOV and range rows use each tracked neighbour's estimated velocity and its
        error bound (:mod:`~swarm_runtime.control.estimator`); the distance rows keep the worst case.
    dynamics : str
        ``"kinematic"`` (the paper: the drone flies its command at once) or ``"lag"``: the controller's model
        of its plant is ``v' = (u - v) / tau_v`` for the planar velocity and the yaw rate, and every CBF
        row is the second-order (HOCBF) row of :mod:`~swarm_runtime.control.dynamics_rows`, on the drone's
        measured twist; neighbours accelerate at most ``accel_max``.
    tau_v : float
        The model's time constant, s (read with ``dynamics = "lag"``).
    accel_max : float
        The neighbours' acceleration bound, m/s^2 (read with ``dynamics = "lag"``; the estimator's bound
        uses it too, ``tracking.accel_max`` defaulting to it).
    lag_gain : float
        kappa >= 1: the HOCBF's second class-K function is ``(kappa / tau_v) psi`` for ``psi >= 0`` and
        ``psi / tau_v`` below (read with ``dynamics = "lag"``; 1 is the plant's own rate, where the measured
        twist cancels from the rows; docs/explanation/dynamics-rows.md).
    """

    beta_deg: float = 100.0
    safe_distance: float = 0.5
    v_max: float = 0.1
    omega_max: float = 1.0
    gamma_f: float = 1.0
    gamma_s: float = 2.0
    max_neighbors: int = 5
    H: tuple[float, float, float] = (1.0, 1.0, 0.05)
    speed_polygon_sides: int = 8
    max_proximity: int = 5
    relaxation: str = "safety-first"
    range_row: bool = False
    gamma_r: float = 2.0
    detection_range: float = 6.0
    neighbor_model: str = "worst-case"
    dynamics: str = "kinematic"
    tau_v: float = 0.3
    accel_max: float = 1.0
    lag_gain: float = 3.0

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")

        if not (isinstance(self.beta_deg, int | float) and 0.0 < self.beta_deg < 180.0):
            raise ParameterError(f"beta_deg must be in (0, 180) degrees, got {self.beta_deg!r}")
        for name in (
            "safe_distance",
            "v_max",
            "omega_max",
            "gamma_f",
            "gamma_s",
            "gamma_r",
            "detection_range",
            "tau_v",
            "accel_max",
            "lag_gain",
        ):
            positive(name)
        if self.lag_gain < 1.0:
            raise ParameterError(f"lag_gain must be >= 1, got {self.lag_gain!r}")
        if not isinstance(self.range_row, bool):
            raise ParameterError(f"range_row must be true or false, got {self.range_row!r}")
        if (
            isinstance(self.max_neighbors, bool)
            or not isinstance(self.max_neighbors, int)
            or self.max_neighbors < 0
        ):
            raise ParameterError(f"max_neighbors must be an int >= 0, got {self.max_neighbors!r}")
        if (
            isinstance(self.speed_polygon_sides, bool)
            or not isinstance(self.speed_polygon_sides, int)
            or self.speed_polygon_sides < 3
        ):
            raise ParameterError(f"speed_polygon_sides must be an int >= 3, got {self.speed_polygon_sides!r}")
        if (
            isinstance(self.max_proximity, bool)
            or not isinstance(self.max_proximity, int)
            or self.max_proximity < 0
        ):
            raise ParameterError(f"max_proximity must be an int >= 0, got {self.max_proximity!r}")
        if self.relaxation not in RELAXATIONS:
            raise ParameterError(
                f"relaxation must be one of {', '.join(RELAXATIONS)}, got {self.relaxation!r}"
            )
        if self.neighbor_model not in NEIGHBOR_MODELS:
            raise ParameterError(
                f"neighbor_model must be one of {', '.join(NEIGHBOR_MODELS)}, got {self.neighbor_model!r}"
            )
        if self.dynamics not in DYNAMICS:
            raise ParameterError(f"dynamics must be one of {', '.join(DYNAMICS)}, got {self.dynamics!r}")
        H = tuple(self.H)
        if len(H) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in H):
            raise ParameterError(f"H must be 3 finite numbers > 0, got {self.H!r}")
        object.__setattr__(self, "H", tuple(float(v) for v in H))

    @property
    def half_fov_tan(self) -> float:
        """t = tan(beta / 2)."""
        return math.tan(math.radians(self.beta_deg) / 2.0)

    @property
    def lag(self) -> bool:
        """Whether the rows are the second-order rows of the lag model (``dynamics = "lag"``)."""
        return self.dynamics == "lag"

    @property
    def rows_per_neighbor(self) -> int:
        """CBF rows of one FOV neighbour: h1, h2, h3, and h4 with the range row."""
        return 4 if self.range_row else 3
