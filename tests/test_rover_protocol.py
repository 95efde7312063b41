"""ArduPilot Rover protocol behaviours ported in sitl/rover: numbers worked out from the source.

Each test names the ArduPilot function whose arithmetic gives its expected values; see
docs/ardupilot-protocol.md for the files and the 4.5 / 4.7 differences.
"""

from __future__ import annotations

import dataclasses

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.rover import ais, overrides, params, streams
from sitl.rover.overrides import UINT16_MAX, OverrideConfig, Overrides
from usv_companion.settings import param_file

# --------------------------------------------------------------------------------------
# RC_CHANNELS_OVERRIDE (GCS_Common.cpp handle_rc_channels_override, RC_Channel.cpp)
# --------------------------------------------------------------------------------------


def _override(**chans: int) -> dict[str, int]:
    """An RC_CHANNELS_OVERRIDE that leaves every channel alone except ``chans``.

    "Leave alone" is UINT16_MAX on channels 1-8 and 0 on channels 9-18.
    """
    fields = {f"chan{i}_raw": UINT16_MAX if i <= 8 else 0 for i in range(1, 19)}
    fields.update({f"chan{k[2:]}_raw": v for k, v in chans.items()})
    return fields


def test_channels_1_to_8_ignore_uint16_max_and_release_on_zero():
    ov = Overrides()
    ov.apply(_override(ch1=1600, ch3=1700), 255, now=0.0)
    # UINT16_MAX on 1-8 skips set_override, so channel 1 keeps 1600 and channel 2 has none.
    r = ov.apply(_override(ch3=0), 255, now=0.5)
    assert r.applied == {3: 0}
    assert ov.value(1, 0.5) == 1600
    assert ov.value(2, 0.5) is None
    # 0 on channels 1-8 is passed to set_override: override_value 0 = released.
    assert ov.value(3, 0.5) is None


def test_channels_9_to_16_ignore_zero_and_uint16_max_release_on_uint16_max_minus_1():
    ov = Overrides()
    ov.apply(_override(ch9=1200, ch16=1900), 255, now=0.0)
    assert ov.value(9, 0.1) == 1200 and ov.value(16, 0.1) == 1900
    # 0 and UINT16_MAX are "ignore this field" on 9-16: nothing changes.
    r = ov.apply(_override(ch9=0, ch16=UINT16_MAX), 255, now=0.2)
    assert r.applied == {}
    assert ov.value(9, 0.2) == 1200 and ov.value(16, 0.2) == 1900
    # UINT16_MAX-1 (65534) becomes set_override(0): released.
    r = ov.apply(_override(ch9=UINT16_MAX - 1), 255, now=0.3)
    assert r.applied == {9: 0}
    assert ov.value(9, 0.3) is None and ov.value(16, 0.3) == 1900


def test_channels_17_and_18_are_never_applied():
    # override_data[] lists chan1_raw..chan16_raw only; NUM_RC_CHANNELS is 16.
    ov = Overrides()
    r = ov.apply(_override(ch17=1500, ch18=1600), 255, now=0.0)
    assert r.applied == {}
    assert ov.value(17, 0.0) is None and ov.value(18, 0.0) is None
    with pytest.raises(ValueError):
        ov.value(19, 0.0)


def test_absent_fields_read_zero_and_release_channels_1_to_8():
    # A MAVLink field left out (zero-trimmed) decodes as 0, which releases channels 1-8.
    ov = Overrides()
    ov.apply(_override(ch1=1600, ch2=1400), 255, now=0.0)
    ov.apply({"chan1_raw": 1650}, 255, now=0.1)
    assert ov.value(1, 0.1) == 1650
    assert ov.value(2, 0.1) is None


def test_pymavlink_message_is_accepted():
    msg = mavlink.MAVLink_rc_channels_override_message(
        1, 1, 1550, UINT16_MAX, 1450, *([UINT16_MAX] * 5), *([0] * 10))
    ov = Overrides()
    assert ov.apply(msg, 255, now=0.0).applied == {1: 1550, 3: 1450}


def test_sender_must_be_the_gcs_4_5():
    # 4.5: msg.sysid != sysid_my_gcs() -> return; SYSID_MYGCS defaults to 255.
    ov = Overrides(OverrideConfig(firmware="4.5"))
    r = ov.apply(_override(ch1=1600), 1, now=0.0)
    assert not r.accepted and not r.gcs_contact and r.applied == {}
    assert ov.value(1, 0.0) is None and ov.last_gcs_seen is None
    assert ov.apply(_override(ch1=1600), 255, now=0.0).accepted
    # 4.5 has no range: MAV_GCS_SYSID_HI is ignored.
    assert not overrides.sysid_is_gcs(251, 250, 252, firmware="4.5")


def test_sender_range_4_7():
    # GCS::sysid_is_gcs: HI <= MAV_GCS_SYSID -> equality; else inclusive range.
    assert overrides.sysid_is_gcs(255, 255, 0, firmware="4.7")
    assert not overrides.sysid_is_gcs(254, 255, 0, firmware="4.7")
    assert overrides.sysid_is_gcs(250, 250, 250, firmware="4.7")
    assert overrides.sysid_is_gcs(251, 250, 252, firmware="4.7")
    assert overrides.sysid_is_gcs(252, 250, 252, firmware="4.7")
    assert not overrides.sysid_is_gcs(253, 250, 252, firmware="4.7")
    ov = Overrides(OverrideConfig(firmware="4.7", gcs_sysid=250, gcs_sysid_hi=252))
    assert ov.apply(_override(ch1=1600), 251, now=0.0).accepted


def test_default_timeout_is_3_s():
    # RC_OVERRIDE_TIME 3.0 -> 3000 ms; has_override: millis() - last_override_time < 3000.
    ov = Overrides()
    ov.apply(_override(ch1=1600), 255, now=10.0)
    assert ov.value(1, 12.999) == 1600
    assert ov.value(1, 13.0) is None
    assert not ov.has_active_overrides(13.0)


def test_zero_disables_and_minus_one_never_expires():
    assert overrides.override_timeout_ms(3.0) == 3000
    assert overrides.override_timeout_ms(0.0) == 0
    assert overrides.override_timeout_ms(1e-9) == 0  # is_zero: |x| < FLT_EPSILON
    assert overrides.override_timeout_ms(-1.0) is None
    off = Overrides(OverrideConfig(override_time_s=0.0))
    r = off.apply(_override(ch1=1600), 255, now=0.0)
    # stored, but has_override() is false at once, so no valid RC input either
    assert r.applied == {1: 1600} and not r.rc_input
    assert off.value(1, 0.0) is None
    forever = Overrides(OverrideConfig(override_time_s=-1.0))
    forever.apply(_override(ch1=1600), 255, now=0.0)
    assert forever.value(1, 1e6) == 1600


def test_rc_options_ignore_bit_keeps_gcs_contact_but_not_rc_input():
    # RC_OPTIONS bit 1 (value 2) = IGNORE_OVERRIDES, read in RC_Channel::update.
    assert overrides.RC_OPTIONS_IGNORE_OVERRIDES == 2
    ov = Overrides(OverrideConfig(rc_options=overrides.RC_OPTIONS_DEFAULT | 2))
    r = ov.apply(_override(ch1=1600), 255, now=0.0)
    assert r.accepted and r.gcs_contact and r.applied == {1: 1600}
    assert not r.rc_input  # update() fails for every channel without a receiver
    assert ov.value(1, 0.0) is None
    assert ov.has_active_overrides(0.0)  # RC_Channels::has_active_overrides ignores the bit


def test_gcs_contact_is_refreshed_even_when_nothing_is_applied():
    # sysid_mygcs_seen(tnow) runs after the channel loop whatever the values were.
    ov = Overrides()
    r = ov.apply(_override(), 255, now=4.0)
    assert r.accepted and r.gcs_contact and r.applied == {} and not r.rc_input
    assert ov.last_gcs_seen == 4.0
    disabled = Overrides(OverrideConfig(overrides_enabled=False))  # RC_OVERRIDE_ENABLE low
    r = disabled.apply(_override(ch1=1600), 255, now=1.0)
    assert r.gcs_contact and r.applied == {} and disabled.value(1, 1.0) is None


def test_rc_input_refresh_needs_an_active_override():
    ov = Overrides()
    assert ov.apply(_override(ch1=1600), 255, now=0.0).rc_input
    # releasing the only override leaves no channel whose update() succeeds
    assert not ov.apply(_override(ch1=0), 255, now=0.1).rc_input
    ov.apply(_override(ch1=1600, ch3=1500), 255, now=0.2)
    assert ov.apply(_override(ch1=0), 255, now=0.3).rc_input  # channel 3 still active


def test_clear_overrides():
    ov = Overrides()
    ov.apply(_override(ch1=1600), 255, now=0.0)
    ov.clear()
    assert ov.value(1, 0.0) is None


# --------------------------------------------------------------------------------------
# Parameters (Rover/Parameters.cpp and the libraries' var_info tables)
# --------------------------------------------------------------------------------------


def test_rover_defaults_4_5():
    d = params.rover_defaults("4.5")
    assert d["SYSID_THISMAV"] == 1 and d["SYSID_MYGCS"] == 255
    assert "MAV_GCS_SYSID" not in d and "MAV1_ADSB" not in d
    assert d["RC_OVERRIDE_TIME"] == 3.0 and d["RC_OPTIONS"] == 32
    assert (d["RCMAP_ROLL"], d["RCMAP_THROTTLE"]) == (1, 3)
    assert [d[f"RC{c}_{k}"] for c in (1, 3) for k in ("MIN", "TRIM", "MAX", "DZ", "REVERSED")] \
        == [1100, 1500, 1900, 30, 0] * 2
    assert [d[f"SERVO{c}_FUNCTION"] for c in range(1, 5)] == [26, 0, 70, 0]
    assert (d["SERVO2_MIN"], d["SERVO2_TRIM"], d["SERVO2_MAX"]) == (1100, 1500, 1900)
    assert (d["MOT_SLEWRATE"], d["MOT_STR_THR_MIX"], d["MOT_THR_MIN"], d["MOT_THR_MAX"]) \
        == (100, 0.5, 0, 100)
    assert (d["MOT_THST_EXPO"], d["MOT_THST_ASYM"], d["MANUAL_STR_EXPO"]) == (0.0, 1.0, 0.0)
    assert (d["FS_ACTION"], d["FS_TIMEOUT"], d["FS_THR_ENABLE"], d["FS_THR_VALUE"]) \
        == (2, 1.5, 1, 910)
    assert (d["FS_GCS_ENABLE"], d["INITIAL_MODE"], d["PILOT_STEER_TYPE"]) == (0, 0, 0)
    assert d["ARMING_CHECK"] == 1 and "ARMING_SKIPCHK" not in d
    assert d["FRAME_CLASS"] == 2  # a boat; the firmware's own default is 1
    # Rover stream rates: 1 Hz everywhere, PARAMS 10 Hz, ADSB 0 (no AIS_VESSEL until asked)
    for link in range(4):
        assert d[f"SR{link}_POSITION"] == 1 and d[f"SR{link}_PARAMS"] == 10
        assert d[f"SR{link}_ADSB"] == 0


def test_rover_defaults_4_7_names():
    d = params.rover_defaults("4.7")
    assert d["MAV_SYSID"] == 1 and d["MAV_GCS_SYSID"] == 255 and d["MAV_GCS_SYSID_HI"] == 0
    assert "SYSID_MYGCS" not in d and "SR0_ADSB" not in d and "ARMING_CHECK" not in d
    assert d["ARMING_SKIPCHK"] == 0
    # GCS.cpp puts channel 0 under group "1": SR0_ is MAV1_.
    assert params.stream_param_prefix(0, "4.7") == "MAV1_"
    assert params.stream_param_prefix(2, "4.5") == "SR2_"
    assert d["MAV1_ADSB"] == 0 and d["MAV4_EXTRA1"] == 1 and d["MAV1_PARAMS"] == 10
    with pytest.raises(ValueError):
        params.rover_defaults("4.6")


def test_param_types():
    assert params.param_type("FRAME_CLASS", "4.5") == mavlink.MAV_PARAM_TYPE_INT8
    assert params.param_type("SYSID_MYGCS", "4.5") == mavlink.MAV_PARAM_TYPE_INT16
    assert params.param_type("RC_OPTIONS", "4.7") == mavlink.MAV_PARAM_TYPE_INT32
    assert params.param_type("RC_OVERRIDE_TIME", "4.7") == mavlink.MAV_PARAM_TYPE_REAL32
    assert params.param_type("SR0_ADSB", "4.5") == mavlink.MAV_PARAM_TYPE_INT16
    with pytest.raises(KeyError):
        params.param_type("SYSID_MYGCS", "4.7")


def test_param_value_encoding():
    f = params.param_value_fields("FRAME_CLASS", 2, mavlink.MAV_PARAM_TYPE_INT8,
                                  count=106, index=-1)
    # mav_param_type(AP_PARAM_INT8) = MAV_PARAM_TYPE_INT8 = 2 (1 is UINT8, never sent)
    assert f == {"param_id": "FRAME_CLASS", "param_value": 2.0, "param_type": 2,
                 "param_count": 106, "param_index": -1}
    # REAL32 values travel as float32: 0.1 -> 0.10000000149011612
    assert params.param_value_fields("X", 0.1, params.REAL32, count=1,
                                     index=0)["param_value"] == pytest.approx(0.1, abs=1e-8)
    assert params.param_value_fields("X", 0.1, params.REAL32, count=1,
                                     index=0)["param_value"] != 0.1
    with pytest.raises(ValueError):
        params.param_value_fields("A_NAME_LONGER_THAN16", 1, params.INT8, count=1, index=0)


def test_set_float_rounding():
    # AP_Param::set_float adds 0.01 (or -0.01) then truncates into the integer type.
    assert params.cast_to_type(2.999, params.INT16) == 3  # 3.009 -> 3
    assert params.cast_to_type(2.5, params.INT16) == 2  # 2.51 -> 2
    assert params.cast_to_type(-2.999, params.INT16) == -3
    assert params.cast_to_type(300, params.INT8) == 127  # constrained to INT8_MAX
    assert params.cast_to_type(0.1, params.REAL32) != 0.1


MAVPROXY = """\
# saved by MAVProxy
FRAME_CLASS      2.000000
RC_OVERRIDE_TIME 3.000000  # trailing comment
SYSID_MYGCS      255
RC_OPTIONS       0x22
"""

MISSION_PLANNER = """\
#NOTE: 2/3/2025 10:00:00 AM
FRAME_CLASS,2
RC_OVERRIDE_TIME,3
SERVO1_FUNCTION,73
"""

QGC = (
    "# Onboard parameters for Vehicle 1\n"
    "#\n"
    "# Stack: ArduPilot\n"
    "# Vehicle-Id Component-Id Name Value Type\n"
    "1\t1\tFRAME_CLASS\t2\t2\n"
    "1\t1\tRC_OVERRIDE_TIME\t3.000000000000000000\t9\n"
    "1\t1\tSERVO3_FUNCTION\t74\t4\n"
)


def test_param_files_three_formats():
    assert param_file.parse_param_file(MAVPROXY) == {
        "FRAME_CLASS": 2.0, "RC_OVERRIDE_TIME": 3.0, "SYSID_MYGCS": 255.0, "RC_OPTIONS": 34.0}
    assert param_file.parse_param_file(MISSION_PLANNER) == {
        "FRAME_CLASS": 2.0, "RC_OVERRIDE_TIME": 3.0, "SERVO1_FUNCTION": 73.0}
    assert param_file.parse_param_file(QGC) == {
        "FRAME_CLASS": 2.0, "RC_OVERRIDE_TIME": 3.0, "SERVO3_FUNCTION": 74.0}
    assert param_file.parse_param_file("A 1\nA 2\n") == {"A": 2.0}  # the later line wins


@pytest.mark.parametrize(("text", "message"), [
    ("FRAME_CLASS 2\nFRAME_CLASS\n", "line 2"),
    ("FRAME_CLASS two\n", "line 1"),
    ("# c\n\nFRAME_CLASS,2,3\n", "line 3"),
    ("A_NAME_LONGER_THAN16 1\n", "line 1"),
    ("x\t1\tFRAME_CLASS\t2\t2\n", "line 1"),
    ("RC_OVERRIDE_TIME nan\n", "line 1"),
])
def test_param_file_errors_name_the_line(text, message):
    with pytest.raises(ValueError, match=message):
        param_file.parse_param_file(text)


# --------------------------------------------------------------------------------------
# Streams (GCS_Common.cpp set_message_interval, GCS_Param.cpp handle_request_data_stream)
# --------------------------------------------------------------------------------------

GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
AIS = mavlink.MAVLINK_MSG_ID_AIS_VESSEL
PARAM_VALUE = mavlink.MAVLINK_MSG_ID_PARAM_VALUE
ACCEPTED, DENIED, FAILED = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                            mavlink.MAV_RESULT_FAILED)


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_default_intervals(fw):
    s = streams.StreamSchedule(fw)
    # get_interval_for_stream: 1000/rate -> POSITION 1 Hz = 1000 ms, PARAMS 10 Hz = 100 ms
    assert s.interval_ms(GPI) == 1000
    assert s.interval_ms(PARAM_VALUE) == 100
    assert s.interval_ms(mavlink.MAVLINK_MSG_ID_HEARTBEAT) == 1000
    assert s.interval_ms(AIS) == 0  # SRn_ADSB / MAVn_ADSB = 0


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_unknown_id_is_denied(fw):
    # mavlink_id_to_ap_message_id -> MSG_LAST -> MAV_RESULT_DENIED
    s = streams.StreamSchedule(fw)
    assert s.set_message_interval(12345, 100000) == DENIED
    assert s.get_message_interval(12345) == (FAILED, 0)
    assert s.get_message_interval(70000) == (FAILED, 0)  # >= 2<<15


def test_param3_denied_only_in_4_7():
    # handle_command_set_message_interval: !is_zero(param3) -> DENIED (added for 4.6, PR #28019)
    assert streams.StreamSchedule("4.7").set_message_interval(GPI, 200000, 1) == DENIED
    s = streams.StreamSchedule("4.5")
    assert s.set_message_interval(GPI, 200000, 1) == ACCEPTED
    assert s.interval_ms(GPI) == 200


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_zero_restores_default_and_minus_one_stops(fw):
    s = streams.StreamSchedule(fw)
    assert s.set_message_interval(GPI, 200000) == ACCEPTED and s.interval_ms(GPI) == 200
    assert s.get_message_interval(GPI) == (ACCEPTED, 200000)
    assert s.set_message_interval(GPI, 0) == ACCEPTED and s.interval_ms(GPI) == 1000
    assert s.set_message_interval(GPI, -1) == ACCEPTED and s.interval_ms(GPI) == 0
    assert s.get_message_interval(GPI) == (ACCEPTED, -1)  # -1 = not streaming
    # AIS_VESSEL's default is its stream's: ADSB 0 Hz -> 0 (not sent)
    s.set_message_interval(AIS, 1000000)
    assert s.interval_ms(AIS) == 1000
    s.set_message_interval(AIS, 0)
    assert s.interval_ms(AIS) == 0


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_clamps(fw):
    s = streams.StreamSchedule(fw)
    # > 60 000 000 us -> 60 000 ms; 1 500 000 us -> 1500 ms
    assert s.set_message_interval(GPI, 90_000_000) == ACCEPTED and s.interval_ms(GPI) == 60000
    assert s.set_message_interval(GPI, 1_500_000) == ACCEPTED and s.interval_ms(GPI) == 1500
    # the loop cap at 50 Hz: 20 000 us period / 800 = 25 ms is the fastest; 25 ms passes
    assert streams.loop_cap_ms(25) == 25 and streams.loop_cap_ms(24) == 25
    assert streams.loop_cap_ms(1, loop_rate_hz=400) == 3  # 2500 us / 800 = 3.125 -> 3
    assert s.set_message_interval(GPI, 25000) == ACCEPTED and s.interval_ms(GPI) == 25


def test_too_fast_capped_in_4_5_denied_in_4_7():
    # 10 000 us = 10 ms: 10*800 = 8000 < 20000. 4.5 set_ap_message_interval raises it to
    # 25 ms; 4.7 set_message_interval denies it (PR #28144).
    old = streams.StreamSchedule("4.5")
    assert old.set_message_interval(GPI, 10000) == ACCEPTED and old.interval_ms(GPI) == 25
    assert old.set_message_interval(GPI, 500) == ACCEPTED  # < 1000 us -> 1 ms -> 25 ms
    assert old.interval_ms(GPI) == 25
    new = streams.StreamSchedule("4.7")
    assert new.set_message_interval(GPI, 10000) == DENIED
    assert new.set_message_interval(GPI, 24000) == DENIED  # 24*800 = 19200 < 20000
    assert new.interval_ms(GPI) == 1000  # unchanged
    assert streams.StreamSchedule("4.7", loop_rate_hz=400).set_message_interval(GPI, 10000) \
        == ACCEPTED


def test_negative_intervals():
    # 4.7: interval_us < 0 other than -1 -> DENIED (PR #29243). 4.5: -2 falls into the
    # "< 1000 us -> 1 ms" branch and is then capped to 25 ms.
    assert streams.StreamSchedule("4.7").set_message_interval(GPI, -2) == DENIED
    old = streams.StreamSchedule("4.5")
    assert old.set_message_interval(GPI, -2) == ACCEPTED and old.interval_ms(GPI) == 25


def test_param_value_interval_is_forced_into_100_to_1000_ms():
    # set_ap_message_interval(MSG_NEXT_PARAM): 0 -> 100, > 1000 -> 1000
    s = streams.StreamSchedule("4.5")
    s.set_message_interval(PARAM_VALUE, -1)
    assert s.interval_ms(PARAM_VALUE) == 100
    s.set_message_interval(PARAM_VALUE, 5_000_000)
    assert s.interval_ms(PARAM_VALUE) == 1000


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_request_data_stream(fw):
    s = streams.StreamSchedule(fw)
    s.set_message_interval(GPI, 200000)
    # MAV_DATA_STREAM_ALL at 4 Hz: every group but PARAMS -> 1000/4 = 250 ms, ADSB included,
    # overriding the per-message interval set before.
    s.request_data_stream(mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    assert s.interval_ms(GPI) == 250 and s.interval_ms(AIS) == 250
    assert s.interval_ms(PARAM_VALUE) == 100
    s.request_data_stream(mavlink.MAV_DATA_STREAM_POSITION, 2, 0)  # start_stop 0 -> rate 0
    assert s.interval_ms(GPI) == 0
    s.request_data_stream(mavlink.MAV_DATA_STREAM_POSITION, 5, 2)  # other start_stop: ignored
    assert s.interval_ms(GPI) == 0
    s.request_data_stream(mavlink.MAV_DATA_STREAM_POSITION, 5, 1)
    assert s.interval_ms(GPI) == 200
    ignoring = streams.StreamSchedule(fw, ignore_streamrate=True)
    ignoring.request_data_stream(mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    assert ignoring.interval_ms(GPI) == 1000


def test_stream_groups():
    for fw in ("4.5", "4.7"):
        assert "AIS_VESSEL" in streams.STREAM_GROUPS[fw]["ADSB"]
        assert "GLOBAL_POSITION_INT" in streams.STREAM_GROUPS[fw]["POSITION"]
    assert streams.STREAM_GROUPS["4.5"]["RAW_CTRL"] == ("RC_CHANNELS_SCALED",)
    assert streams.STREAM_GROUPS["4.7"]["RAW_CTRL"] == ()


ATT = mavlink.MAVLINK_MSG_ID_ATTITUDE
HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
#: Every message the schedule knows but PARAM_VALUE (on its own at 100 ms; ArduPilot sends
#: one only while parameters are queued).
EVERY = frozenset(streams.msg_id(n) for n in streams.KNOWN_MESSAGES["4.5"]) - {PARAM_VALUE}


def test_a_bucket_goes_out_together_in_ap_message_order():
    """GCS_Common.cpp: messages of one interval share a bucket, sent back to back in
    ap_message order, first one interval after they were set (Rover's 1 Hz defaults)."""
    s = streams.StreamSchedule("4.5")
    assert s.due(0.0, EVERY) == ([], []) and s.due(0.999, EVERY) == ([], [])
    own, streamed = s.due(1.0, EVERY)
    assert own == [HEARTBEAT]
    assert streamed.index(ATT) < streamed.index(GPI)  # MSG_ATTITUDE before MSG_LOCATION
    gps, ekf = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT
    assert streamed.index(gps) < streamed.index(ekf)  # the firmware's log agrees
    assert len(streamed) == len(set(streamed)) and s.due(1.001, EVERY) == ([], [])
    assert s.due(2.0, frozenset({GPI})) == ([], [GPI])  # only what can be sent is listed


def test_the_state_stream_at_40_hz_is_one_bucket_on_a_regular_clock():
    s = streams.StreamSchedule("4.5")
    for mid in (ATT, GPI):
        assert s.set_message_interval(mid, 25000, 0.0, now_s=10.0) == streams.ACCEPTED
    assert s.interval_ms(ATT) == s.interval_ms(GPI) == 25
    together = sent = 0
    for k in range(1, 1001):  # 1 s, the loop every 1 ms
        _, out = s.due(10.0 + k * 0.001, frozenset({ATT, GPI}))
        sent += ATT in out
        together += out[:2] == [ATT, GPI]
    assert sent == together == 40  # at 10.025, 10.050, ..., 11.000
    # called every 7 ms the bucket still averages its interval (last_sent += interval)
    n = sum(ATT in s.due(11.0 + k * 0.007, EVERY)[1] for k in range(1, 1001))
    assert 279 <= n <= 280  # 7 s at 40 Hz; last_sent = now would give 7000 / 28 = 250


def test_an_eleventh_interval_shares_the_closest_bucket():
    """Ten buckets (GCS.h); with none free a message joins the bucket of the closest
    interval, which GET_MESSAGE_INTERVAL then reports; an emptied bucket is freed."""
    s = streams.StreamSchedule("4.5")  # every default stream in the 1000 ms bucket
    names = ("SYS_STATUS", "VFR_HUD", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "GPS_RAW_INT",
             "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "EKF_STATUS_REPORT")
    for i, name in enumerate(names):  # nine more intervals: 100, 200, ..., 900 ms
        s.set_message_interval(streams.msg_id(name), (i + 1) * 100_000)
    s.set_message_interval(GPI, 330_000)
    assert s.interval_ms(GPI) == 300  # the closest of 100..1000 ms
    assert s.get_message_interval(GPI) == (streams.ACCEPTED, 300_000)
    vfr = streams.msg_id("VFR_HUD")
    s.set_message_interval(vfr, -1)  # the 200 ms bucket empties, and is free again
    assert s.interval_ms(vfr) == 0
    s.set_message_interval(GPI, 330_000)
    assert s.interval_ms(GPI) == 330


# --------------------------------------------------------------------------------------
# AIS (libraries/AP_AIS/AP_AIS.cpp)
# --------------------------------------------------------------------------------------

SHIP = ais.AisVessel(
    mmsi=235009802, last_update=100.0, lat=ais.ais_position(51.5), lon=ais.ais_position(-0.1),
    sog=123, cog=2345, heading=235, rot=20, nav_status=0, position_accuracy=True,
    ship_type=70, bow=100, stern=20, port=5, starboard=10, callsign="GBTT", name="EXAMPLE SHIP")

# POSITION_ACCURACY 1 | VALID_COG 2 | VALID_VELOCITY 4 | VALID_TURN_RATE 16 |
# VALID_DIMENSIONS 64 | VALID_CALLSIGN 2048 | VALID_NAME 4096 = 6231
SHIP_FLAGS = 6231


def test_ais_vessel_fields_4_7():
    f = ais.ais_vessel_fields(SHIP, now=105.5, firmware="4.7")
    # lat 51.5 deg = 30 900 000 (1/10000 min) x 16.666666030883789 (the float scale the
    # firmware uses, tests/test_conformance_ais.py) = 514 999 980.3 -> 514 999 980 degE7
    assert (f["lat"], f["lon"]) == (514999980, -999999)
    assert (f["COG"], f["heading"]) == (23450, 23500)  # 234.5 deg, 235 deg in cdeg
    # 12.3 kn x 0.5144445 (1/1.94384449f) x 100 = 632.77 -> 632 cm/s
    assert f["velocity"] == 632
    # (20/4.733)^2 = 17.856 deg/min x 100/60 = 29.76 -> 29 cdeg/s
    assert f["turn_rate"] == 29
    assert f["flags"] == SHIP_FLAGS
    assert f["tslc"] == 5  # (105 500 - 100 000) ms x 0.001 = 5.5 -> 5
    assert (f["dimension_bow"], f["dimension_port"], f["type"]) == (100, 5, 70)
    assert (f["callsign"], f["name"], f["MMSI"]) == ("GBTT", "EXAMPLE SHIP", 235009802)
    assert set(f) == set(mavlink.MAVLink_ais_vessel_message.fieldnames)


def test_ais_vessel_fields_4_5():
    f = ais.ais_vessel_fields(SHIP, now=105.5, firmware="4.5")
    # factor (1.0f/600000.0f)*1e7 = 16.6666666246 (float constant): 30 900 000 x it
    # = 514 999 998.7 -> 514 999 998; -60000 x it = -999 999.997 -> -999 999
    assert (f["lat"], f["lon"]) == (514999998, -999999)
    assert f["velocity"] == 123  # raw SOG, 0.1 knot
    assert f["turn_rate"] == 2  # (20/4.733)^2 / 6 = 2.976 -> 2
    assert f["flags"] == SHIP_FLAGS and f["COG"] == 23450


def test_ais_unavailable_values():
    blank = ais.AisVessel(mmsi=1, last_update=1.0)  # sog 1023, cog 3600, hdg 511, rot -128
    new = ais.ais_vessel_fields(blank, 1.0, "4.7")
    assert (new["COG"], new["velocity"], new["turn_rate"], new["heading"], new["flags"]) \
        == (0, 0, 0, 51100, 0)
    old = ais.ais_vessel_fields(blank, 1.0, "4.5")
    # 4.5 keeps 36000 and 1023, and computes (-128/4.733)^2/6 = 121.9 -> 121 without a flag
    assert (old["COG"], old["velocity"], old["turn_rate"], old["heading"], old["flags"]) \
        == (36000, 1023, 121, 51100, 0)
    with pytest.raises(ValueError):
        ais.ais_vessel_fields(ais.AisVessel(mmsi=2), 1.0)  # no position report


def test_ais_turn_rate_and_special_flags():
    sign_only = mavlink.AIS_FLAGS_VALID_TURN_RATE | mavlink.AIS_FLAGS_TURN_RATE_SIGN_ONLY
    right = dataclasses.replace(SHIP, rot=127)
    f = ais.ais_vessel_fields(right, 105.5, "4.7")
    assert f["turn_rate"] == 1 and f["flags"] & sign_only == sign_only
    assert ais.ais_vessel_fields(right, 105.5, "4.5")["turn_rate"] == 127
    # -50: (50/4.733)^2 = 111.6 deg/min x 100/60 = 186 -> capped at 126, sign kept
    left = dataclasses.replace(SHIP, rot=-50)
    assert ais.ais_vessel_fields(left, 105.5, "4.7")["turn_rate"] == -126
    assert ais.ais_vessel_fields(left, 105.5, "4.5")["turn_rate"] == 18  # 111.6/6, no sign
    fast = dataclasses.replace(SHIP, sog=1022, bow=511, starboard=63)
    flags = ais.ais_vessel_fields(fast, 105.5, "4.7")["flags"]
    assert flags & mavlink.AIS_FLAGS_HIGH_VELOCITY
    assert flags & mavlink.AIS_FLAGS_LARGE_BOW_DIMENSION
    assert flags & mavlink.AIS_FLAGS_LARGE_STARBOARD_DIMENSION
    no_dims = dataclasses.replace(SHIP, port=0, callsign="", name="")
    flags = ais.ais_vessel_fields(no_dims, 105.5, "4.7")["flags"]
    assert flags == SHIP_FLAGS - 64 - 2048 - 4096


def _vessel(mmsi: int, t: float, lat: float = 51.5) -> ais.AisVessel:
    return ais.AisVessel(mmsi=mmsi, last_update=t, lat=ais.ais_position(lat),
                         lon=ais.ais_position(-0.1))


@pytest.mark.parametrize("fw", ["4.5", "4.7"])
def test_ais_round_robin_and_30_s_resend(fw):
    s = ais.AisSender(fw)
    for mmsi in (1, 2, 3):
        assert s.update(_vessel(mmsi, 1.0))
    assert s.capacity == 8  # the list grows by chunks of 8
    # _send_index starts at 0 and is incremented before the check: slots 1, 2, then 0
    assert [s.send(2.0)["MMSI"] for _ in range(3)] == [2, 3, 1]
    assert s.send(2.0) is None  # nothing updated, nothing older than 30 s
    # resend needs now - last_send > 30000 ms: 32.0 s is exactly 30 000 ms, not enough
    assert s.send(32.0) is None
    # 32.001: slots checked from 1 again (the None call went full circle back to 0)
    assert [s.send(32.001)["MMSI"] for _ in range(3)] == [2, 3, 1]
    # an update (a newer position report) makes a vessel due at once
    s.update(_vessel(3, 33.0))
    f = s.send(33.5)
    assert f["MMSI"] == 3 and f["tslc"] == 0
    assert s.send(33.5) is None


def test_ais_static_only_vessel_is_not_sent():
    s = ais.AisSender()
    s.update(ais.AisVessel(mmsi=7, name="NO FIX"))  # type 5 only: last_update_ms == 0
    assert s.send(10.0) is None


def test_ais_list_limit():
    # AIS_LIST_MAX 25: the list expands by 8 while smaller than 25, so it holds 32.
    s = ais.AisSender("4.7")
    for mmsi in range(1, 33):
        assert s.update(_vessel(mmsi, 1.0, lat=51.5 + mmsi * 0.01))
    assert s.capacity == 32
    assert not s.update(_vessel(99, 1.0))  # full, no own position: dropped
    # with our position the farthest vessel (mmsi 32) makes way for a closer one
    assert s.update(_vessel(99, 1.0, lat=51.5), own_position=(51.5, -0.1))
    assert {v.mmsi for v in s.vessels} == set(range(1, 32)) | {99}
    assert not s.update(_vessel(100, 1.0, lat=60.0), own_position=(51.5, -0.1))


def test_ais_expiry():
    # AIS_TIME_OUT 600 s. 4.7: now - last >= 600 000 ms. 4.5: last < now - 600 000 (strict).
    for fw, at_600, after in (("4.7", 0, 0), ("4.5", 1, 0)):
        s = ais.AisSender(fw)
        s.update(_vessel(1, 10.0))
        s.expire(610.0)
        assert len(s.vessels) == at_600
        s.expire(610.001)
        assert len(s.vessels) == after
