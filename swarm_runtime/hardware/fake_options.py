"""The fake vehicles' options (``swarm hardware fake`` and ``python -m swarm_runtime.hardware.fake``).

Apart from the fake's package so that the ``swarm`` parser can offer them without importing pymavlink.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field


@dataclass(frozen=True)
class FakeOptions:
    """The knobs of ``swarm hardware fake`` (see :class:`~.protocol.FakeVehicle` for each).

    ``estimator`` None: ``"vision"`` when the hardware file's pose source is mocap (the vehicle is meant to
    fly on forwarded mocap), else ``"gnss"``.
    """

    estimator: str | None = None
    battery_time: float = 600.0
    battery_start: float = 1.0
    failsafe_at: float | None = None
    deaf_at: float | None = None
    params: dict[str, float] = field(default_factory=dict)


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param wants NAME=NUMBER, got {text!r}") from None


def add_fake_arguments(parser: argparse.ArgumentParser) -> None:
    """The fake's own options (for ``swarm hardware fake`` and ``python -m swarm_runtime.hardware.fake``)."""
    parser.add_argument("--estimator", choices=("gnss", "vision"),
                        help="gnss: GPS-aided; vision: valid only with fused mocap / vision poses, drifting "
                             "without (default: vision when the hardware file's source is mocap)")  # fmt: skip
    parser.add_argument("--battery-time", type=float, default=600.0, metavar="S",
                        help="s of flight on a full battery (default 600)")  # fmt: skip
    parser.add_argument("--battery-start", type=float, default=1.0, metavar="FRACTION",
                        help="initial charge, 0-1 (default 1)")  # fmt: skip
    parser.add_argument("--failsafe-at", type=float, metavar="S",
                        help="fail safe (land, with a failsafe text) S s after lift-off; SIGUSR2 does it at once")  # fmt: skip
    parser.add_argument("--deaf-at", type=float, metavar="S",
                        help="hear nothing from S s after lift-off while still sending (a vehicle that stops "
                             "hearing its ground station, on purpose)")  # fmt: skip
    parser.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                        help="set an autopilot parameter at start (repeatable), e.g. COM_LOW_BAT_ACT=2")  # fmt: skip


def options_from_args(args: argparse.Namespace) -> FakeOptions:
    """:class:`FakeOptions` from parsed :func:`add_fake_arguments` options."""
    return FakeOptions(
        estimator=args.estimator,
        battery_time=args.battery_time,
        battery_start=args.battery_start,
        failsafe_at=args.failsafe_at,
        deaf_at=args.deaf_at,
        params=dict(args.param),
    )
