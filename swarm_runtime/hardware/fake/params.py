"""The fake autopilots' parameters: a small realistic table per personality, and their wire encoding.

What the parameter protocol needs (``mavlink_parameters.cpp`` of PX4; ``GCS_Param.cpp`` of ArduPilot; the
shared notes' "Parameter protocol"):

- PX4 has only INT32 (6) and REAL32 (9) parameters and encodes INT32 *bytewise* into PARAM_VALUE's float
  field (an int 1 travels as the float whose bits are 0x00000001, 1.4e-45); its AUTOPILOT_VERSION says
  so (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``). A PARAM_SET of the wrong type is ignored.
- ArduPilot has INT8 (2), INT16 (4), INT32 (6) and REAL32 (9) and *C-casts* (an int 1 travels as 1.0;
  ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``); a PARAM_SET's type is not checked, the value is
  converted to the parameter's own type.

Values the fake departs from the real defaults in are marked "fake:" below, with the reason.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

__all__ = [
    "INT8",
    "INT16",
    "INT32",
    "REAL32",
    "UINT32",
    "Param",
    "ParamTable",
    "copter_params",
    "px4_params",
]

INT8, INT16, UINT32, INT32, REAL32 = 2, 4, 5, 6, 9
_INT_RANGE = {INT8: (-(2**7), 2**7 - 1), INT16: (-(2**15), 2**15 - 1), INT32: (-(2**31), 2**31 - 1)}


@dataclass
class Param:
    """One parameter: its id (<= 16 characters), value and MAV_PARAM_TYPE."""

    name: str
    value: float | int
    type: int


def px4_params(system_id: int, estimator: str) -> list[Param]:
    """PX4's parameters as far as a ground station, MAVSDK and this fake use them.

    ``estimator`` ``"gnss"`` (GPS fused, no vision: PX4's defaults) or ``"vision"`` (a mocap lab's setting:
    EKF2_GPS_CTRL 0, EKF2_EV_CTRL 15 = horizontal + vertical position + velocity + yaw, height from vision).
    """
    vision = estimator == "vision"
    return [
        Param("MAV_SYS_ID", system_id, INT32),
        Param("MAV_TYPE", 2, INT32),  # quadrotor
        Param("SYS_AUTOSTART", 4001, INT32),  # generic quadcopter
        Param("COM_OF_LOSS_T", 1.0, REAL32),
        Param("COM_OBL_RC_ACT", 4, INT32),  # fake: 4 Land (PX4's default is 0 Position), a lab without RC
        Param("COM_DISARM_LAND", 0.5, REAL32),  # fake: 0.5 s (PX4: 2 s) to keep tests short
        Param("COM_DISARM_PRFLT", 10.0, REAL32),
        Param("COM_DL_LOSS_T", 10, INT32),
        Param("NAV_DLL_ACT", 0, INT32),
        Param("COM_LOW_BAT_ACT", 0, INT32),  # 0 warning only (PX4's default), 2 land, 3 return / land
        Param("MIS_TAKEOFF_ALT", 2.5, REAL32),
        Param("MPC_XY_CRUISE", 5.0, REAL32),
        Param("MPC_LAND_SPEED", 0.7, REAL32),
        Param("MPC_TKO_SPEED", 1.5, REAL32),
        Param("RTL_RETURN_ALT", 60.0, REAL32),
        Param("BAT1_N_CELLS", 4, INT32),
        Param("BAT1_V_CHARGED", 4.05, REAL32),
        Param("BAT1_V_EMPTY", 3.6, REAL32),
        Param("BAT1_CAPACITY", 5000.0, REAL32),  # fake: 5000 mAh (PX4: -1, unknown)
        Param("BAT_LOW_THR", 0.15, REAL32),
        Param("BAT_CRIT_THR", 0.07, REAL32),
        Param("BAT_EMERGEN_THR", 0.05, REAL32),
        Param("EKF2_GPS_CTRL", 0 if vision else 7, INT32),
        Param("EKF2_EV_CTRL", 15 if vision else 0, INT32),
        Param("EKF2_HGT_REF", 3 if vision else 1, INT32),
        Param("EKF2_EV_DELAY", 0.0, REAL32),
        Param("EKF2_NOAID_TOUT", 5_000_000, INT32),  # us of dead reckoning before the position is invalid
    ]


def copter_params(system_id: int, estimator: str) -> list[Param]:
    """ArduCopter's parameters as far as a ground station and this fake use them (units as ArduPilot's:
    cm, cm/s, V, mAh). ``estimator`` as for :func:`px4_params` (``"vision"``: EK3 sources 6 = ExternalNav)."""
    source = 6 if estimator == "vision" else 3
    return [
        Param("SYSID_THISMAV", system_id, INT16),
        Param("FRAME_CLASS", 1, INT8),  # quad
        Param("GUID_TIMEOUT", 3.0, REAL32),
        Param("PILOT_TKOFF_ALT", 0.0, REAL32),
        Param("LAND_SPEED", 50, INT16),
        Param("WPNAV_SPEED", 1000.0, REAL32),
        Param("WPNAV_SPEED_UP", 250.0, REAL32),
        Param("RTL_ALT", 1500, INT32),
        Param("DISARM_DELAY", 10, INT8),
        Param("ARMING_CHECK", 1, INT32),
        Param("FS_GCS_ENABLE", 0, INT8),
        Param("BATT_MONITOR", 4, INT8),
        Param("BATT_CAPACITY", 5000, INT32),
        Param("BATT_LOW_VOLT", 14.4, REAL32),  # fake: for its 4S pack (ArduPilot: 10.5)
        Param("BATT_CRT_VOLT", 14.0, REAL32),  # fake: for its 4S pack (ArduPilot: 0, off)
        Param("BATT_LOW_MAH", 0.0, REAL32),
        Param("BATT_CRT_MAH", 0.0, REAL32),
        Param("BATT_FS_LOW_ACT", 0, INT8),  # 0 none, 1 land, 2 RTL
        Param("BATT_FS_CRT_ACT", 0, INT8),
        Param("EK3_SRC1_POSXY", source, INT8),
        Param("EK3_SRC1_VELXY", source, INT8),
        Param("EK3_SRC1_POSZ", 6 if estimator == "vision" else 1, INT8),
        Param("EK3_SRC1_YAW", 6 if estimator == "vision" else 1, INT8),
    ]


class ParamTable:
    """An ordered parameter table with its wire encoding (``"bytewise"``: PX4; ``"c_cast"``: ArduPilot).

    Raises
    ------
    ValueError
        An unknown encoding.
    """

    def __init__(self, params: list[Param], encoding: str) -> None:
        if encoding not in ("bytewise", "c_cast"):
            raise ValueError(f"encoding must be 'bytewise' or 'c_cast', got {encoding!r}")
        self.encoding = encoding
        self._params = list(params)
        self._index = {p.name: i for i, p in enumerate(self._params)}

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def names(self) -> list[str]:
        """Ids in index order."""
        return [p.name for p in self._params]

    def by_index(self, index: int) -> Param | None:
        """The parameter at ``index``, or None."""
        return self._params[index] if 0 <= index < len(self._params) else None

    def index(self, name: str) -> int:
        """The index of ``name`` (-1 if unknown)."""
        return self._index.get(name, -1)

    def find(self, name: str) -> Param | None:
        """The parameter ``name``, or None."""
        i = self._index.get(name)
        return None if i is None else self._params[i]

    def get(self, name: str) -> float:
        """The value of ``name`` as a number (a KeyError for an unknown name: the fake's own table)."""
        return float(self._params[self._index[name]].value)

    def override(self, name: str, value: float) -> None:
        """Set ``name`` from the fake's own options (the value converted to its type).

        Raises
        ------
        KeyError
            Not in the table.
        """
        p = self._params[self._index[name]]
        p.value = self._typed(value, p.type)

    def encode(self, p: Param) -> float:
        """PARAM_VALUE's float field for ``p``."""
        if p.type == REAL32:
            return float(p.value)
        if self.encoding == "bytewise":
            return struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
        return float(p.value)

    def decode(self, wire: float, wire_type: int) -> float | int:
        """A PARAM_SET's value as the number it stands for."""
        if wire_type == REAL32:
            return wire
        if self.encoding == "bytewise":
            return struct.unpack("<i", struct.pack("<f", wire))[0]
        return int(round(wire)) if math.isfinite(wire) else 0

    def set(self, name: str, wire: float, wire_type: int) -> tuple[Param | None, str]:
        """Apply a PARAM_SET: ``(param, "ok")``; ``(None, "unknown")``; ``(param, "type")`` for a PX4 type
        mismatch (nothing is changed, nothing is answered, as PX4 does)."""
        p = self.find(name)
        if p is None:
            return None, "unknown"
        if self.encoding == "bytewise":
            if (wire_type == REAL32) != (p.type == REAL32):
                return p, "type"
            p.value = self._typed(self.decode(wire, wire_type), p.type)
        else:  # ArduPilot converts whatever came to the parameter's own type
            p.value = self._typed(wire, p.type)
        return p, "ok"

    def hash_value(self) -> float:
        """PX4's ``_HASH_CHECK`` value: a CRC32 over the names and values, bytewise in the float field."""
        crc = 0
        for p in self._params:
            crc = zlib.crc32(f"{p.name}={p.value}".encode(), crc)
        return struct.unpack("<f", struct.pack("<I", crc & 0xFFFFFFFF))[0]

    @staticmethod
    def _typed(value: float, ptype: int) -> float | int:
        if ptype == REAL32:
            return float(struct.unpack("<f", struct.pack("<f", float(value)))[0])
        lo, hi = _INT_RANGE.get(ptype, _INT_RANGE[INT32])
        return max(lo, min(hi, int(round(value)) if math.isfinite(value) else 0))
