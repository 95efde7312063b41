"""RC_CHANNELS_OVERRIDE as ArduPilot Rover takes it: sender check, per-channel rules, timeout.

Ports ``GCS_MAVLINK::handle_rc_channels_override`` (libraries/GCS_MAVLink/GCS_Common.cpp),
``GCS::sysid_is_gcs`` (libraries/GCS_MAVLink/GCS.cpp, 4.7), ``RC_Channel::set_override`` /
``has_override`` / ``update`` (libraries/RC_Channel/RC_Channel.cpp),
``RC_Channels::get_override_timeout_ms`` (libraries/RC_Channel/RC_Channel.h) and
``RC_Channels::read_input`` / ``has_active_overrides`` / ``clear_overrides``
(libraries/RC_Channel/RC_Channels.cpp). Times are seconds; ArduPilot's millisecond clock is
modelled by rounding to whole milliseconds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

UINT16_MAX = 0xFFFF
#: RC_Channels has 16 channels (NUM_RC_CHANNELS); chan17_raw/chan18_raw are never read.
NUM_RC_CHANNELS = 16
#: RC_OPTIONS bit 1, RC_Channels::Option::IGNORE_OVERRIDES ("Ignore MAVLink Overrides").
RC_OPTIONS_IGNORE_OVERRIDES = 1 << 1
#: RC_OPTIONS default: Option::ARMING_CHECK_THROTTLE (bit 5), RC_Channels_VarInfo.h.
RC_OPTIONS_DEFAULT = 1 << 5
#: FLT_EPSILON, used by ArduPilot's is_positive()/is_zero().
_FLT_EPSILON = 1.1920928955078125e-07

FIRMWARES = ("4.5", "4.7")


def check_firmware(firmware: str) -> str:
    """Return ``firmware`` if it is "4.5" or "4.7", else raise ValueError."""
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware must be one of {FIRMWARES}, not {firmware!r}")
    return firmware


def millis(t: float) -> int:
    """Seconds to ArduPilot milliseconds (AP_HAL::millis)."""
    return round(t * 1000.0)


def sysid_is_gcs(sysid: int, gcs_sysid: int, gcs_sysid_hi: int = 0, firmware: str = "4.5") -> bool:
    """Whether ``sysid`` is the ground station.

    4.5: ``msg.sysid != sysid_my_gcs()`` (SYSID_MYGCS), GCS_Common.cpp
    ``handle_rc_channels_override``. 4.7: ``GCS::sysid_is_gcs`` (GCS.cpp): MAV_GCS_SYSID alone
    when MAV_GCS_SYSID_HI <= MAV_GCS_SYSID, else the inclusive range.
    """
    if check_firmware(firmware) == "4.5":
        return sysid == gcs_sysid
    if gcs_sysid_hi <= gcs_sysid:
        return sysid == gcs_sysid
    return gcs_sysid <= sysid <= gcs_sysid_hi


def override_timeout_ms(override_time_s: float) -> int | None:
    """RC_OVERRIDE_TIME as ``RC_Channels::get_override_timeout_ms`` reads it.

    Returns the timeout in ms, 0 when overrides are disabled (value 0), or None when they
    never time out (negative, e.g. -1).
    """
    if override_time_s >= _FLT_EPSILON:  # is_positive
        return int(override_time_s * 1e3)
    if abs(override_time_s) < _FLT_EPSILON:  # is_zero
        return 0
    return None


def override_channel_values(msg: Any) -> list[int]:
    """The 18 ``chanN_raw`` values of an RC_CHANNELS_OVERRIDE message.

    Takes a pymavlink message, a mapping with ``chanN_raw`` keys, or a sequence of values.
    An absent field reads 0, as MAVLink decodes a missing (zero-trimmed) field.
    """
    if isinstance(msg, Mapping):
        return [int(msg.get(f"chan{i}_raw", 0)) for i in range(1, 19)]
    if isinstance(msg, Sequence) and not isinstance(msg, (str, bytes)):
        values = [int(v) for v in msg]
        if len(values) > 18:
            raise ValueError(f"RC_CHANNELS_OVERRIDE has 18 channels, got {len(values)}")
        return values + [0] * (18 - len(values))
    return [int(getattr(msg, f"chan{i}_raw", 0)) for i in range(1, 19)]


def decode_override(values: Sequence[int]) -> dict[int, int]:
    """Channel (1-based) -> value passed to ``RC_Channels::set_override``; 0 means release.

    ``GCS_MAVLINK::handle_rc_channels_override``: channels 1-8 ignore UINT16_MAX and release
    on 0; channels 9-16 ignore 0 and UINT16_MAX and release on UINT16_MAX-1; 17-18 are never
    read (the override_data array stops at chan16_raw).
    """
    out: dict[int, int] = {}
    for i, v in enumerate(values[:NUM_RC_CHANNELS]):
        if i < 8:
            if v != UINT16_MAX:
                out[i + 1] = v
        elif v not in (0, UINT16_MAX):
            out[i + 1] = 0 if v == UINT16_MAX - 1 else v
    return out


@dataclass(frozen=True)
class OverrideConfig:
    """The parameters and switches that shape override handling."""

    firmware: str = "4.5"
    gcs_sysid: int = 255  # SYSID_MYGCS (4.5) / MAV_GCS_SYSID (4.7)
    gcs_sysid_hi: int = 0  # MAV_GCS_SYSID_HI (4.7 only)
    override_time_s: float = 3.0  # RC_OVERRIDE_TIME
    rc_options: int = RC_OPTIONS_DEFAULT  # RC_OPTIONS
    overrides_enabled: bool = True  # RC_OVERRIDE_ENABLE aux switch (gcs_overrides_enabled)
    has_receiver: bool = False  # RC_Channels::has_had_rc_receiver(), RC_OPTIONS bit 0 clear

    def __post_init__(self) -> None:
        check_firmware(self.firmware)

    @property
    def ignore_overrides(self) -> bool:
        """RC_OPTIONS bit 1 (IGNORE_OVERRIDES) is set."""
        return bool(self.rc_options & RC_OPTIONS_IGNORE_OVERRIDES)


@dataclass(frozen=True)
class OverrideResult:
    """What one RC_CHANNELS_OVERRIDE did."""

    accepted: bool  # passed the GCS sysid check
    applied: dict[int, int] = field(default_factory=dict)  # channel -> stored value, 0 = release
    gcs_contact: bool = False  # refreshes the GCS failsafe's last-seen time
    rc_input: bool = False  # Rover::read_radio would refresh failsafe.last_valid_rc_ms


def refreshes_gcs_contact(sender_sysid: int, config: OverrideConfig) -> bool:
    """Whether an override from ``sender_sysid`` refreshes GCS contact.

    4.5 calls ``gcs().sysid_myggcs_seen(tnow)``, 4.7 ``sysid_mygcs_seen(tnow)``, at the end of
    ``handle_rc_channels_override`` for every message that passes the sysid check, whatever its
    channel values, RC_OPTIONS or RC_OVERRIDE_ENABLE; Rover::gcs_failsafe_check reads that time.
    """
    return sysid_is_gcs(sender_sysid, config.gcs_sysid, config.gcs_sysid_hi, config.firmware)


class Overrides:
    """RC override state of the 16 RC_Channel objects."""

    def __init__(self, config: OverrideConfig | None = None) -> None:
        self.config = config or OverrideConfig()
        self._value = [0] * NUM_RC_CHANNELS  # RC_Channel::override_value
        self._time_ms = [0] * NUM_RC_CHANNELS  # RC_Channel::last_override_time
        self.last_gcs_seen: float | None = None

    def apply(self, msg: Any, sender_sysid: int, now: float) -> OverrideResult:
        """Handle one RC_CHANNELS_OVERRIDE from ``sender_sysid`` at ``now`` (s)."""
        cfg = self.config
        if not refreshes_gcs_contact(sender_sysid, cfg):
            return OverrideResult(accepted=False)
        decoded = decode_override(override_channel_values(msg))
        applied: dict[int, int] = {}
        if cfg.overrides_enabled:  # RC_Channel::set_override returns early otherwise
            for channel, value in decoded.items():
                self._value[channel - 1] = value
                self._time_ms[channel - 1] = millis(now)
                applied[channel] = value
        self.last_gcs_seen = now
        return OverrideResult(True, applied, True, bool(applied) and self.rc_input_valid(now))

    def _active(self, index: int, now: float) -> bool:
        """``RC_Channel::has_override``."""
        if self._value[index] == 0:
            return False
        timeout = override_timeout_ms(self.config.override_time_s)
        if timeout is None:
            return True
        if timeout == 0:
            return False
        return millis(now) - self._time_ms[index] < timeout

    def value(self, channel: int, now: float) -> int | None:
        """PWM the override puts into ``radio_in`` of ``channel`` (1-18), or None.

        ``RC_Channel::update``: the override is used while ``has_override()`` and RC_OPTIONS
        lacks IGNORE_OVERRIDES. Channels 17 and 18 are never overridden.
        """
        if not 1 <= channel <= 18:
            raise ValueError(f"RC channel must be 1-18, not {channel}")
        if channel > NUM_RC_CHANNELS or self.config.ignore_overrides:
            return None
        return self._value[channel - 1] if self._active(channel - 1, now) else None

    def has_active_overrides(self, now: float) -> bool:
        """``RC_Channels::has_active_overrides`` (ignores the RC_OPTIONS bit, as ArduPilot)."""
        return any(self._active(i, now) for i in range(NUM_RC_CHANNELS))

    def rc_input_valid(self, now: float) -> bool:
        """Whether ``RC_Channels::read_input`` returns true after a new override.

        Some ``RC_Channel::update`` must succeed: an active, not ignored override, or a
        receiver. Rover::read_radio then sets ``failsafe.last_valid_rc_ms``; without a
        receiver nothing else refreshes it, so the throttle failsafe starts 500 ms after the
        last override message (Rover::radio_failsafe_check).
        """
        if self.config.has_receiver:
            return True
        return not self.config.ignore_overrides and self.has_active_overrides(now)

    def state(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Every channel's override value and time (ms): what a received message can change."""
        return tuple(self._value), tuple(self._time_ms)

    def clear(self) -> None:
        """``RC_Channels::clear_overrides``, called by Rover::failsafe_trigger."""
        self._value = [0] * NUM_RC_CHANNELS
        self._time_ms = [0] * NUM_RC_CHANNELS
