"""Default parameters of ArduPilot Rover that the SITL serves, its parameter table, PARAM_VALUE
encoding, param files.

Each ParamSpec names the ArduPilot file that defines the parameter (its ``var_info`` entry).
Parameter files are parsed the way MAVProxy (``pymavlink/mavparm.py``, ``MAVParmDict.load``),
Mission Planner (``NAME,VALUE``) and QGroundControl (``ParameterManager``: tab separated
``sysid compid name value type``) write them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover.overrides import RC_OPTIONS_DEFAULT, check_firmware
from usv_companion.mavlink.protocol import f32
from usv_companion.settings.param_file import MAX_NAME_LEN

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

#: FRAME_CLASS value of a boat (Rover/Parameters.cpp, @Values 2:Boat); the firmware default is 1.
BOAT_FRAME_CLASS = 2

#: Rover's stream groups in GCS_MAVLINK::streams order and their default rates in Hz:
#: Rover/GCS_Mavlink.cpp GCS_MAVLINK_Parameters::var_info (4.5) and
#: libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp AP_MAV_DEFAULT_STREAM_RATE_* (4.7).
STREAM_DEFAULT_RATES_HZ: dict[str, int] = {
    "RAW_SENS": 1, "EXT_STAT": 1, "RC_CHAN": 1, "RAW_CTRL": 1, "POSITION": 1,
    "EXTRA1": 1, "EXTRA2": 1, "EXTRA3": 1, "PARAMS": 10, "ADSB": 0,
}

_RCV = "libraries/RC_Channel/RC_Channels_VarInfo.h"
_RC = "libraries/RC_Channel/RC_Channel.cpp"
_SRV = "libraries/SRV_Channel/SRV_Channel.cpp"
_MOT = "libraries/AR_Motors/AP_MotorsUGV.cpp"
_MAP = "libraries/AP_RCMapper/AP_RCMapper.cpp"
_RP = "Rover/Parameters.cpp"
_ARM = "libraries/AP_Arming/AP_Arming.cpp"


@dataclass(frozen=True)
class ParamSpec:
    """One served parameter: name, default, MAV_PARAM_TYPE, defining file, firmware."""

    name: str
    default: float
    mav_type: int
    source: str
    firmware: str = "both"  # "4.5", "4.7" or "both"
    note: str = ""


def stream_param_prefix(link: int, firmware: str) -> str:
    """Stream-rate prefix of MAVLink channel ``link`` (0 = SERIAL0/USB).

    4.5: ``SR{link}_`` (Rover/Parameters.cpp GOBJECTN gcsN). 4.7: ``MAV{link+1}_``
    (GCS.cpp AP_SUBGROUPVARPTR(_chan[0], "1") under GOBJECT(_gcs, "MAV")).
    """
    return f"SR{link}_" if check_firmware(firmware) == "4.5" else f"MAV{link + 1}_"


def _specs() -> tuple[ParamSpec, ...]:
    s: list[ParamSpec] = [
        ParamSpec("SYSID_THISMAV", 1, INT16, _RP, "4.5", "MAV_SYSTEM_ID"),
        ParamSpec("SYSID_MYGCS", 255, INT16, _RP, "4.5"),
        ParamSpec("MAV_SYSID", 1, INT16, "libraries/GCS_MAVLink/GCS.cpp", "4.7",
                  "MAV_SYSID_DEFAULT; type taken from the converted SYSID_THISMAV (INT16)"),
        ParamSpec("MAV_GCS_SYSID", 255, INT16, "libraries/GCS_MAVLink/GCS.cpp", "4.7"),
        ParamSpec("MAV_GCS_SYSID_HI", 0, INT16, "libraries/GCS_MAVLink/GCS.cpp", "4.7"),
        ParamSpec("RC_OVERRIDE_TIME", 3.0, REAL32, _RCV),
        ParamSpec("RC_OPTIONS", RC_OPTIONS_DEFAULT, INT32, _RCV, note="ARMING_CHECK_THROTTLE"),
        ParamSpec("RCMAP_ROLL", 1, INT8, _MAP),
        ParamSpec("RCMAP_PITCH", 2, INT8, _MAP),
        ParamSpec("RCMAP_THROTTLE", 3, INT8, _MAP),
        ParamSpec("RCMAP_YAW", 4, INT8, _MAP),
    ]
    for ch in range(1, 5):
        s += [
            ParamSpec(f"RC{ch}_MIN", 1100, INT16, _RC),
            ParamSpec(f"RC{ch}_TRIM", 1500, INT16, _RC),
            ParamSpec(f"RC{ch}_MAX", 1900, INT16, _RC),
            # RC_Channel default 0; Rover::init_rc_in (Rover/radio.cpp) set_default_dead_zone(30)
            # on steering (RCMAP_ROLL), throttle and lateral (RCMAP_YAW); pitch keeps 0 (the
            # 4.7 firmware: RC2_DZ 0, RC1/3/4_DZ 30).
            ParamSpec(f"RC{ch}_DZ", 0 if ch == 2 else 30, INT16, "Rover/radio.cpp",
                      note="RC_Channel.cpp default 0"),
            ParamSpec(f"RC{ch}_REVERSED", 0, INT8, _RC),
        ]
    s += [
        ParamSpec("PILOT_STEER_TYPE", 0, INT8, _RP),
        ParamSpec("MOT_SLEWRATE", 100, INT16, _MOT),
        ParamSpec("MOT_STR_THR_MIX", 0.5, REAL32, _MOT),
        ParamSpec("MOT_THR_MIN", 0, INT8, _MOT),
        ParamSpec("MOT_THR_MAX", 100, INT8, _MOT),
        ParamSpec("MOT_THST_EXPO", 0.0, REAL32, _MOT),
        ParamSpec("MOT_THST_ASYM", 1.0, REAL32, _MOT),
        ParamSpec("MANUAL_STR_EXPO", 0.0, REAL32, _RP, note="ParametersG2 index 55, Rover 4.4+"),
    ]
    # SERVO1/SERVO3 defaults from Rover::load_parameters: set_default_function(CH_1, k_steering)
    # and (CH_3, k_throttle); the others keep SRV_Channel's 0 (Disabled).
    for ch, function in ((1, 26), (2, 0), (3, 70), (4, 0)):
        s += [
            ParamSpec(f"SERVO{ch}_FUNCTION", function, INT16, _SRV if function == 0 else _RP),
            ParamSpec(f"SERVO{ch}_MIN", 1100, INT16, _SRV),
            ParamSpec(f"SERVO{ch}_TRIM", 1500, INT16, _SRV),
            ParamSpec(f"SERVO{ch}_MAX", 1900, INT16, _SRV),
            ParamSpec(f"SERVO{ch}_REVERSED", 0, INT8, _SRV),
        ]
    s += [
        ParamSpec("FS_ACTION", 2, INT8, _RP, note="FailsafeAction::Hold"),
        ParamSpec("FS_TIMEOUT", 1.5, REAL32, _RP),
        ParamSpec("FS_THR_ENABLE", 1, INT8, _RP, note="FS_THR_ENABLED"),
        ParamSpec("FS_THR_VALUE", 910, INT16, _RP),
        ParamSpec("FS_GCS_ENABLE", 0, INT8, _RP, note="FS_GCS_DISABLED"),
        ParamSpec("FS_GCS_TIMEOUT", 5.0, REAL32, _RP, note="ParametersG2 index 56, Rover 4.4+"),
        ParamSpec("INITIAL_MODE", 0, INT8, _RP, note="Mode::Number::MANUAL"),
        ParamSpec("ARMING_CHECK", 1, INT32, _ARM, "4.5", "ARMING_CHECK_ALL"),
        ParamSpec("ARMING_SKIPCHK", 0, INT32, _ARM, "4.7", "replaces ARMING_CHECK, inverted"),
        ParamSpec("FRAME_CLASS", 1, INT8, _RP, note="1 Rover; the SITL serves 2 (Boat)"),
        # SIM_RC_FAIL (AP_Int8 rc_fail, SITL::SIM var_info): 0 a receiver with every channel
        # at 1500, 1 no pulses, 2 every channel at 1500 but throttle (channel 3) at 950.
        ParamSpec("SIM_RC_FAIL", 0, INT8, "libraries/SITL/SITL.cpp", note="SITL_RCFail"),
    ]
    for firmware, source in (("4.5", "Rover/GCS_Mavlink.cpp"),
                             ("4.7", "libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp")):
        for link in range(4):
            prefix = stream_param_prefix(link, firmware)
            s += [ParamSpec(prefix + group, rate, INT16, source, firmware)
                  for group, rate in STREAM_DEFAULT_RATES_HZ.items()]
    return tuple(s)


PARAM_SPECS: tuple[ParamSpec, ...] = _specs()


def param_specs(firmware: str) -> list[ParamSpec]:
    """The ParamSpecs served for ``firmware``, in serving order."""
    check_firmware(firmware)
    return [p for p in PARAM_SPECS if p.firmware in ("both", firmware)]


def rover_defaults(firmware: str) -> dict[str, float]:
    """Name -> default value for a boat (FRAME_CLASS=2) on ``firmware`` ("4.5" or "4.7")."""
    out = {p.name: float(p.default) for p in param_specs(firmware)}
    out["FRAME_CLASS"] = float(BOAT_FRAME_CLASS)
    return out


def param_type(name: str, firmware: str) -> int:
    """MAV_PARAM_TYPE of ``name`` (``GCS_MAVLINK::mav_param_type``); KeyError if not served."""
    for p in param_specs(firmware):
        if p.name == name:
            return p.mav_type
    raise KeyError(name)



def cast_to_type(value: float, mav_type: int) -> float:
    """The value an AP_Param of ``mav_type`` holds after ``AP_Param::set_float``.

    libraries/AP_Param/AP_Param.cpp: integers get 0.01 added (subtracted when negative),
    are constrained to the type's range, then truncated; floats are stored as float32.
    """
    if mav_type == REAL32:
        return f32(value)
    bits = {INT8: 8, INT16: 16, INT32: 32}[mav_type]
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    v = f32(f32(value) + f32(-0.01 if value < 0 else 0.01))
    return float(int(min(max(v, lo), hi)))


def param_value_fields(name: str, value: float, mav_type: int, *, count: int,
                       index: int) -> dict[str, object]:
    """PARAM_VALUE fields as GCS_Param.cpp sends them.

    ``param_value`` is ``cast_to_float`` of the stored value; ``param_type`` is
    ``mav_param_type`` (INT8/INT16/INT32, anything else REAL32); ``param_count`` is
    ``AP_Param::count_parameters()``; ``param_index`` is the position in the list for
    PARAM_REQUEST_LIST (``_queued_parameter_index``), the requested index for a
    PARAM_REQUEST_READ by index, and -1 for a read by name and for the PARAM_SET reply
    (``send_parameter_value``).
    """
    if len(name) > MAX_NAME_LEN:
        raise ValueError(f"parameter name longer than {MAX_NAME_LEN}: {name!r}")
    return {
        "param_id": name,
        "param_value": f32(cast_to_type(value, mav_type)),
        "param_type": mav_type,
        "param_count": count,
        "param_index": index,
    }


def param_name(raw: bytes | str) -> str:
    """A param_id as text: up to its first NUL."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]


class ParamTable:
    """Rover's parameters: name -> value, typed as AP_Param stores them, in serving order."""

    def __init__(self, firmware: str, values: Mapping[str, float] | None = None) -> None:
        self.firmware = firmware
        self.types = {p.name: p.mav_type for p in param_specs(firmware)}
        self.values = rover_defaults(firmware)
        unknown = sorted(set(values or {}) - set(self.values))
        if unknown:
            raise ValueError(f"not a parameter of Rover {firmware} in this SITL: {unknown[0]}")
        for name, value in (values or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def set(self, name: str, value: float) -> None:
        """`AP_Param::set_float`: the value cast to the parameter's type."""
        self.values[name] = cast_to_type(value, self.types[name])

    def value_message(self, name: str, index: int = -1) -> Any:
        """PARAM_VALUE of one parameter (index -1: a read by name or a PARAM_SET reply)."""
        fields = param_value_fields(
            name, self.values[name], self.types[name], count=len(self.values), index=index
        )
        fields["param_id"] = str(fields["param_id"]).encode()
        fields["param_index"] = index & 0xFFFF  # -1 is 65535 on the wire (uint16)
        return mavlink.MAVLink_param_value_message(**fields)

    def gcs_sysid(self) -> tuple[int, int]:
        """(SYSID_MYGCS, 0) in 4.5, (MAV_GCS_SYSID, MAV_GCS_SYSID_HI) in 4.7."""
        if self.firmware == "4.5":
            return int(self.values["SYSID_MYGCS"]), 0
        return int(self.values["MAV_GCS_SYSID"]), int(self.values["MAV_GCS_SYSID_HI"])

    def stream_rates(self) -> dict[str, int]:
        """The first link's stream group rates (SR0_* in 4.5, MAV1_* in 4.7), Hz."""
        prefix = "SR0_" if self.firmware == "4.5" else "MAV1_"
        return {
            k.removeprefix(prefix): int(v) for k, v in self.values.items() if k.startswith(prefix)
        }
