"""MAVLink 2 signing without sockets: keys, interoperability with pymavlink, what is
rejected, the far-future lock-out pymavlink is open to, timestamps across restarts."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.events import Send
from usv_companion.mavlink.signing import (
    RESERVE,
    Signing,
    SigningConfig,
    TimestampStore,
    frame,
    key_from_passphrase,
    open_signing,
    parse_hex_key,
    reframe,
    timestamp_of,
)
from usv_companion.mavlink.wire import Wire, for_log
from usv_companion.schema import SetupError

KEY = hashlib.sha256(b"the key").digest()
OTHER = hashlib.sha256(b"another key").digest()
NOW = 1.75e9


def clock() -> float:
    return NOW


def heartbeat() -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 3, 3)


def signed(key: bytes = KEY, system: int = 1, component: int = 1, stamp: int | None = None,
           link: int = 0) -> bytes:  # fmt: skip
    """A heartbeat from system/component signed with `key` at timestamp `stamp`."""
    buf = heartbeat().pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))
    return reframe(bytes(buf), key, link, timestamp_of(NOW) + 1 if stamp is None else stamp)


def test_passphrase_key_is_sha256_as_mavproxy_makes_it() -> None:
    assert key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    assert parse_hex_key(KEY.hex().upper() + "\n") == KEY
    for bad in ("abc", "zz" * 32):
        with pytest.raises(ValueError):
            parse_hex_key(bad)


def test_our_signatures_and_pymavlinks_verify_each_other() -> None:
    ours = Signing(KEY, clock=clock)
    theirs = mavlink.MAVLink(None)
    theirs.signing.secret_key = KEY
    theirs.signing.timestamp = timestamp_of(NOW)
    wire = Wire(1, 1, ours)
    buf = wire.encode(heartbeat())
    (msg,) = theirs.parse_buffer(buf)
    assert msg.get_type() == "HEARTBEAT" and msg._signed
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key, sender.signing.sign_outgoing = KEY, True
    sender.signing.timestamp = timestamp_of(NOW) + 5
    assert ours.check(bytes(heartbeat().pack(sender))) is None
    assert for_log(buf) == bytes(heartbeat().pack(mavlink.MAVLink(None, 1, 1)))  # unsigned


def test_unsigned_wrong_key_tampered_replayed_and_stale_are_rejected() -> None:
    s = Signing(KEY, [mavlink.MAVLINK_MSG_ID_RADIO_STATUS], clock=clock)
    unsigned = bytes(heartbeat().pack(mavlink.MAVLink(None, 1, 1)))
    assert s.check(unsigned) == "unsigned"
    radio = mavlink.MAVLink_radio_status_message(200, 190, 100, 40, 30, 0, 0)
    assert s.check(bytes(radio.pack(mavlink.MAVLink(None, 51, 68)))) is None  # allowed
    assert s.check(signed(OTHER)) == "bad signature"
    genuine = signed()
    tampered = bytearray(genuine)
    tampered[12] ^= 1
    assert s.check(bytes(tampered)) == "bad signature"
    assert s.check(genuine) is None
    assert s.check(genuine) == "replayed (old signing timestamp)"
    stale = signed(system=7, stamp=timestamp_of(NOW) - 2 * 60 * 100_000)
    assert s.check(stale) == "old signing timestamp on a new stream"
    v1 = b"\xfe" + bytes(8)
    assert s.check(v1) == "unsigned"


def test_a_forged_far_future_timestamp_does_not_lock_out_the_genuine_stream() -> None:
    future = timestamp_of(NOW) + 10**12
    forged = signed(OTHER, stamp=future)
    genuine = signed(stamp=timestamp_of(NOW) + 10)
    # pymavlink stores the forged timestamp before checking the signature: locked out
    theirs = mavlink.MAVLink(None)
    theirs.signing.secret_key = KEY
    theirs.signing.timestamp = timestamp_of(NOW)
    theirs.robust_parsing = True
    assert theirs.parse_buffer(forged)[0].get_type() == "BAD_DATA"
    assert theirs.parse_buffer(genuine)[0].get_type() == "BAD_DATA"
    # ours checks the signature first
    ours = Signing(KEY, clock=clock)
    assert ours.check(forged) == "bad signature"
    assert ours.check(genuine) is None
    assert ours.timestamp < future


def test_timestamps_never_go_backwards_across_restarts_and_clock_steps(tmp_path: Path) -> None:
    store = TimestampStore(tmp_path / "ts")
    t = [NOW]
    s = Signing(KEY, store=store, clock=lambda: t[0])
    wire = Wire(1, 191, s)
    stamps = [int.from_bytes(wire.encode(heartbeat())[-12:-6], "little") for _ in range(50)]
    assert stamps == sorted(set(stamps)) and stamps[0] >= timestamp_of(NOW)
    assert store.load() >= stamps[-1] + RESERVE - 50  # reserved before it was used
    t[0] = NOW - 3600.0  # the clock steps back an hour
    later = int.from_bytes(wire.encode(heartbeat())[-12:-6], "little")
    assert later == stamps[-1] + 1
    # a crash (no close): a new process with no clock at all starts above everything sent
    s2 = Signing(KEY, store=store, clock=lambda: 0.0)
    assert s2.timestamp > later
    s2.close()  # a clean stop stores where to go on from
    assert store.load() == s2.timestamp + 1


def test_open_signing_reads_key_and_passphrase_files_and_never_shows_the_key(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    s = open_signing(SigningConfig(key_file=str(key_file)), "service")
    assert s is not None and s.store is not None
    assert s.store.path == tmp_path / "key.service-timestamp"
    assert KEY.hex() not in repr(s) and KEY.hex() not in str(vars(SigningConfig()))
    phrase = tmp_path / "phrase"
    phrase.write_text("correct horse\n")
    p = open_signing(SigningConfig(passphrase_file=str(phrase)), "sitl", clock)
    assert p is not None and p.check(signed(key_from_passphrase("correct horse"))) is None
    assert open_signing(SigningConfig(), "service") is None
    with pytest.raises(SetupError, match="cannot read the signing key"):
        open_signing(SigningConfig(key_file=str(tmp_path / "missing")), "service")
    key_file.write_text("not hex")
    with pytest.raises(SetupError, match="not a signing key") as err:
        open_signing(SigningConfig(key_file=str(key_file)), "service")
    assert "not hex" not in str(err.value)
    assert all(KEY.hex() not in r.getMessage() for r in caplog.records)


def test_frame_matches_pymavlink_packing() -> None:
    packer = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    buf = bytes(heartbeat().pack(packer))
    assert frame(0, buf[10:-2], 0, 3, 4) == buf


def test_the_session_counts_rejections_of_the_wire() -> None:
    from test_session import make_session

    s = make_session()
    events: list = []
    wire = Wire(0, 0, Signing(KEY, clock=clock), lambda r: events.extend(s.rejected(r)))
    wire.decode(bytes(heartbeat().pack(mavlink.MAVLink(None, 1, 1))))
    wire.decode(signed(OTHER))
    wire.decode(signed(OTHER))
    assert s.status()["rejected"] == {"signing: unsigned": 1, "signing: bad signature": 2}
    texts = [e.msg.text for e in events if isinstance(e, Send)]
    assert texts == []  # no STATUSTEXT before the autopilot is known
    assert [e.text for e in events] == ["rejected: signing: unsigned",
                                        "rejected: signing: bad signature"]  # fmt: skip


# --- clock skew at start-up (a Raspberry Pi without RTC or GPS) ----------------------------

SKEW_S = 600  # ten minutes
UNIT = 100_000  # timestamp units per second


@pytest.mark.parametrize("autopilot_ahead_s", [-SKEW_S, SKEW_S])
def test_the_first_authentic_stream_is_accepted_whatever_the_skew(autopilot_ahead_s: int) -> None:
    s = Signing(KEY, clock=clock)
    ours = s.timestamp
    first = ours + autopilot_ahead_s * UNIT
    assert s.check(signed(stamp=first)) is None
    assert s.skewed_stream == (((0, 1, 1), SKEW_S) if autopilot_ahead_s < 0 else None)
    # the stream is recorded: its packets must go on increasing
    assert s.check(signed(stamp=first)) == "replayed (old signing timestamp)"
    assert s.check(signed(stamp=first + 10)) is None
    # our timestamp is never lowered, and is raised to a peer ahead of us
    assert s.timestamp == max(ours, first + 10)
    out = int.from_bytes(s.sign(signed())[-12:-6], "little")
    assert out > max(ours, first + 10)
    # after the first authentic packet the one-minute window applies to new streams again
    old = min(ours, first) - 2 * 60 * UNIT
    assert s.check(signed(system=7, stamp=old)) == "old signing timestamp on a new stream"
    assert s.check(signed(system=8, stamp=s.timestamp - 30 * UNIT)) is None  # within a minute


def test_a_replayed_old_packet_after_start_up_is_still_rejected() -> None:
    s = Signing(KEY, clock=clock)
    recorded = signed(stamp=timestamp_of(NOW - 3600))  # an authentic packet an hour old
    assert s.check(signed(stamp=timestamp_of(NOW) + 5)) is None  # the genuine autopilot
    assert s.check(recorded) == "replayed (old signing timestamp)"  # same stream
    assert s.check(signed(component=2, stamp=timestamp_of(NOW - 3600))) == (
        "old signing timestamp on a new stream"
    )
    assert s.skewed_stream is None


def test_only_one_skewed_stream_and_only_an_authentic_one() -> None:
    s = Signing(KEY, clock=clock)
    behind = timestamp_of(NOW) - SKEW_S * UNIT
    # a wrong signature or an unsigned packet does not count as the first authentic packet
    assert s.check(signed(OTHER, stamp=behind)) == "bad signature"
    assert s.check(bytes(heartbeat().pack(mavlink.MAVLink(None, 1, 1)))) == "unsigned"
    assert not s.authentic_seen
    assert s.check(signed(stamp=behind)) is None
    assert s.check(signed(system=2, stamp=behind + 1)) == "old signing timestamp on a new stream"
