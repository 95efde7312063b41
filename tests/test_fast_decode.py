"""`fast_decode` gives pymavlink's own decode, object for object, or declines."""

from __future__ import annotations

import hashlib
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink import fast_decode
from usv_companion.mavlink.session_settings import RECEIVED_IDS
from usv_companion.mavlink.signing import Signing, reframe, timestamp_of
from usv_companion.mavlink.wire import BAD_PACKET, Wire

KEY = hashlib.sha256(b"the key").digest()
NOW = 1.75e9
IDS = sorted(fast_decode.LAYOUTS)
HOT = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE)


def state(m: Any) -> tuple[Any, dict[str, Any]]:
    """Everything a decoded message holds (floats by their bits: NaN equals NaN)."""
    d = {k: struct.pack("<d", v) if isinstance(v, float) else v for k, v in vars(m).items()}
    d["_header"] = vars(d["_header"])
    return type(m), d


def pymavlink_decode(packet: bytes) -> Any:
    return mavlink.MAVLink(None).decode(bytearray(packet))


def message(msg_id: int, raw: bytes) -> Any:
    """A message of `msg_id` whose payload (wire order) is `raw`."""
    cls = mavlink.mavlink_map[msg_id]
    t = cls.unpacker.unpack(raw)
    return cls(*[t[i] for i in cls.orders])


@st.composite
def packets(draw: st.DrawFn, ids: list[int] = IDS) -> bytes:
    """A packet of a scalar message as pymavlink packs it: random payload bits, a random
    run of trailing zeros (MAVLink 2 trims them), either version, signed or not."""
    msg_id = draw(st.sampled_from(ids))
    size = mavlink.mavlink_map[msg_id].unpacker.size
    raw = draw(st.binary(min_size=size, max_size=size))
    zeros = draw(st.integers(0, size))
    raw = raw[: size - zeros] + bytes(zeros)
    packer = mavlink.MAVLink(None, srcSystem=draw(st.integers(0, 255)),
                             srcComponent=draw(st.integers(0, 255)))  # fmt: skip
    packer.seq = draw(st.integers(0, 255))
    v1 = msg_id < 256 and draw(st.booleans())
    buf = bytes(message(msg_id, raw).pack(packer, force_mavlink1=v1))
    if not v1 and draw(st.booleans()):
        buf = reframe(buf, KEY, draw(st.integers(0, 255)), draw(st.integers(0, 2**48 - 1)))
    return buf


@settings(max_examples=600, deadline=None)
@given(packets())
def test_every_scalar_message_decodes_as_pymavlink_decodes_it(packet: bytes) -> None:
    ours, parser = fast_decode.decode(mavlink.MAVLink(None), packet), mavlink.MAVLink(None)
    theirs = parser.decode(bytearray(packet))
    assert ours is not None
    assert state(ours) == state(theirs)


@settings(max_examples=300, deadline=None)
@given(packets(HOT))
def test_the_state_messages_decode_as_pymavlink_decodes_them(packet: bytes) -> None:
    ours = fast_decode.decode(mavlink.MAVLink(None), packet)
    assert ours is not None and state(ours) == state(pymavlink_decode(packet))


@settings(max_examples=200, deadline=None)
@given(packets(), st.data())
def test_a_packet_pymavlink_refuses_is_declined(packet: bytes, data: st.DataObject) -> None:
    """A bad CRC, a bad length or a bad magic: declined, and pymavlink raises on it."""
    bad = bytearray(packet)
    signature = 13 if packet[0] == 0xFD and packet[2] & 1 else 0
    how = data.draw(st.sampled_from(["crc", "length", "magic", "cut"]))
    if how == "crc":
        bad[len(bad) - 2 - signature] ^= data.draw(st.integers(1, 255))
    elif how == "length":
        bad[1] = (bad[1] + data.draw(st.integers(1, 255))) % 256
    elif how == "magic":
        bad[0] = data.draw(st.sampled_from([0x00, 0x55, 0xFC, 0xFF]))
    else:
        bad = bad[: data.draw(st.integers(0, len(bad) - 1))]
    assert fast_decode.decode(mavlink.MAVLink(None), bytes(bad)) is None
    with pytest.raises(Exception):  # noqa: B017 (pymavlink raises more than MAVError)
        pymavlink_decode(bytes(bad))


def test_a_payload_longer_than_the_class_knows_is_cut_as_pymavlink_cuts_it() -> None:
    """Extension fields of a newer dialect: the payload beyond the class's size ignored."""
    m = mavlink.MAVLink_attitude_message(1234, 0.1, 0.2, 1.5, 0.01, 0.02, 0.3)
    buf = bytes(m.pack(mavlink.MAVLink(None, 1, 1)))
    body = bytearray(buf[:-2]) + b"\x07\x08\x09"
    body[1] += 3
    crc = mavlink.x25crc(bytes(body[1:]) + bytes((m.crc_extra,))).crc
    longer = bytes(body) + struct.pack("<H", crc)
    ours = fast_decode.decode(mavlink.MAVLink(None), longer)
    assert ours is not None and state(ours) == state(pymavlink_decode(longer))


def test_messages_with_arrays_or_strings_are_declined() -> None:
    p = mavlink.MAVLink(None, 1, 1)
    for m in (
        mavlink.MAVLink_statustext_message(6, b"hello", 0, 0),
        mavlink.MAVLink_param_value_message(b"SYSID_THISMAV", 1.0, 9, 900, 0),
    ):
        assert m.get_msgId() not in fast_decode.LAYOUTS
        assert fast_decode.decode(mavlink.MAVLink(None), bytes(m.pack(p))) is None
    assert {*HOT, mavlink.MAVLINK_MSG_ID_HEARTBEAT} <= set(fast_decode.LAYOUTS)


def test_signed_packets_are_counted_and_a_parser_checking_signatures_declined() -> None:
    m = mavlink.MAVLink_attitude_message(1234, 0.1, 0.2, 1.5, 0.01, 0.02, 0.3)
    buf = reframe(bytes(m.pack(mavlink.MAVLink(None, 1, 1))), KEY, 0, 1)
    ours, theirs = mavlink.MAVLink(None), mavlink.MAVLink(None)
    assert state(fast_decode.decode(ours, buf)) == state(theirs.decode(bytearray(buf)))
    assert ours.signing.sig_count == theirs.signing.sig_count == 1
    checking = mavlink.MAVLink(None)
    checking.signing.secret_key = KEY
    assert fast_decode.decode(checking, buf) is None


def test_a_bad_crc_decodes_where_pymavlink_is_told_to_ignore_crcs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    m = mavlink.MAVLink_attitude_message(1234, 0.1, 0.2, 1.5, 0.01, 0.02, 0.3)
    bad = bytearray(m.pack(mavlink.MAVLink(None, 1, 1)))
    bad[-1] ^= 0xFF
    monkeypatch.setattr(mavlink, "MAVLINK_IGNORE_CRC", 1)
    ours = fast_decode.decode(mavlink.MAVLink(None), bytes(bad))
    assert ours is not None and state(ours) == state(pymavlink_decode(bytes(bad)))


def test_without_the_native_crc_pymavlinks_python_crc_is_used(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    m = mavlink.MAVLink_global_position_int_message(9, 473977420, 85455940, 1, 2, 3, 4, 5, 6)
    buf = bytes(m.pack(mavlink.MAVLink(None, 1, 1)))
    monkeypatch.setattr(fast_decode, "MCRF4XX", None)
    monkeypatch.setattr(mavlink, "x25crc", mavlink._x25crc_slow)
    ours = fast_decode.decode(mavlink.MAVLink(None), buf)
    assert ours is not None and state(ours) == state(pymavlink_decode(buf))
    assert fast_decode.decode(mavlink.MAVLink(None), buf[:-1] + bytes((buf[-1] ^ 1,))) is None


def wires(signing: bool) -> tuple[list[str], Wire, list[str], Wire]:
    """Two service wires, the second decoding through pymavlink only, and their rejections."""
    out = []
    for _ in range(2):
        rejected: list[str] = []
        s = Signing(KEY, clock=lambda: NOW) if signing else None
        out += [rejected, Wire(0, 0, s, rejected.append, wanted=RECEIVED_IDS)]
    return out[0], out[1], out[2], out[3]


@settings(max_examples=200, deadline=None)
@given(st.lists(packets(HOT), min_size=1, max_size=3), st.booleans(), st.data())
def test_the_wire_accepts_and_rejects_what_it_did_with_pymavlink_alone(
    packets: list[bytes], signing: bool, data: st.DataObject
) -> None:
    """Datagrams of state messages, some with a bad CRC, signed with the key or not, through
    the service's wire: the same messages and the same rejections as through pymavlink."""
    ours_rejected, ours, theirs_rejected, theirs = wires(signing)
    stamp = timestamp_of(NOW)
    for packet in packets:
        stamp += 1
        if signing and packet[0] == 0xFD and data.draw(st.booleans()):
            packet = reframe(packet, KEY, 0, stamp)
        if data.draw(st.booleans()):
            flip = bytearray(packet)
            flip[data.draw(st.integers(10, len(flip) - 1))] ^= 0x5A
            packet = bytes(flip)
        got = ours.decode(packet, datagram=True)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(fast_decode, "decode", lambda parser, packet: None)
            want = theirs.decode(packet, datagram=True)
        assert [state(m) for m in got] == [state(m) for m in want]
    assert ours_rejected == theirs_rejected
    assert all(r == BAD_PACKET or r.startswith("signing: ") for r in ours_rejected)
