"""The paper's math, what a drone's onboard computer imports: SE(2) frames (eq. 2), the FOV CBF QP
(eqs. 3-11) and its exact solver, coverage control (eqs. 12-14), the task controllers and one drone's
controller. Pure: no Zenoh, no MCAP, nothing of the package but its errors."""
