"""`fast_encode` packs as pymavlink packs, bytes and what it leaves on the message, or
declines."""

from __future__ import annotations

import copy
import hashlib
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_fast_decode import message, state

from usv_companion.mavlink import fast_decode, fast_encode
from usv_companion.mavlink.output import rc_override
from usv_companion.mavlink.wire import Wire

IDS = sorted(cls.id for cls in fast_encode.PACKERS)


@st.composite
def messages(draw: st.DrawFn) -> Any:
    """A scalar message of random field bits, a random run of them zero at the end."""
    msg_id = draw(st.sampled_from(IDS))
    size = mavlink.mavlink_map[msg_id].unpacker.size
    raw = draw(st.binary(min_size=size, max_size=size))
    zeros = draw(st.integers(0, size))
    return message(msg_id, raw[: size - zeros] + bytes(zeros))


def packer(draw: st.DrawFn) -> Any:
    p = mavlink.MAVLink(None, srcSystem=draw(st.integers(0, 255)),
                        srcComponent=draw(st.integers(0, 255)))  # fmt: skip
    p.seq = draw(st.integers(0, 255))
    return p


@settings(max_examples=600, deadline=None)
@given(messages(), st.data())
def test_every_scalar_message_packs_as_pymavlink_packs_it(msg: Any, data: st.DataObject) -> None:
    p = packer(data.draw)
    theirs = copy.deepcopy(msg)
    want = bytes(theirs.pack(p))
    assert fast_encode.encode(msg, p) == want
    assert state(msg) == state(theirs)  # _payload, _header, _msgbuf, _crc as _pack leaves them


def test_the_setpoint_packs_as_pymavlink_packs_it_and_decodes_back() -> None:
    for values in ({1: 1600, 3: 1400}, {1: 0, 3: 0}, {}):
        msg = rc_override(1, values)
        p = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
        want = bytes(copy.deepcopy(msg).pack(p))
        buf = fast_encode.encode(msg, p)
        assert buf == want
        assert mavlink.MAVLink(None).decode(bytearray(buf)).to_dict() == msg.to_dict()


def test_the_telemetry_and_a_statustext_pack_as_pymavlink_packs_them() -> None:
    """String fields: packed from the raw bytes, as their class's `pack` does."""
    p = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    for msg in (
        mavlink.MAVLink_named_value_float_message(1234, b"cbf_B", 0.25),
        mavlink.MAVLink_statustext_message(6, b"engaged in MANUAL", 0, 0),
        mavlink.MAVLink_statustext_message(4, b"x" * 50, 7, 1),
    ):
        theirs = copy.deepcopy(msg)
        assert fast_encode.encode(msg, p) == bytes(theirs.pack(p))
        assert state(msg) == state(theirs)


def test_a_signing_packer_and_messages_with_arrays_are_declined() -> None:
    p = mavlink.MAVLink(None, 1, 1)
    assert fast_encode.encode(mavlink.MAVLink_gps_rtcm_data_message(0, 3, [1, 2, 3]), p) is None
    p.signing.secret_key, p.signing.sign_outgoing = hashlib.sha256(b"k").digest(), True
    assert fast_encode.encode(rc_override(1, {1: 1600}), p) is None


def test_without_the_native_crc_pymavlinks_python_crc_is_used(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    msg = rc_override(1, {1: 1600, 3: 1400})
    want = bytes(copy.deepcopy(msg).pack(mavlink.MAVLink(None, 255, 191)))
    monkeypatch.setattr(fast_decode, "MCRF4XX", None)  # the one copy of the CRC
    monkeypatch.setattr(mavlink, "x25crc", mavlink._x25crc_slow)
    assert fast_encode.encode(msg, mavlink.MAVLink(None, 255, 191)) == want


def test_the_wire_sends_what_it_sent_with_pymavlink_alone() -> None:
    """Sequence numbers and identity as before, a STATUSTEXT through pymavlink."""
    ours, theirs = Wire(255, 191), Wire(255, 191)
    for msg in (rc_override(1, {1: 1600}), mavlink.MAVLink_statustext_message(6, b"hi", 0, 0)):
        for _ in range(3):
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(fast_encode, "encode", lambda msg, packer: None)
                want = theirs.encode(copy.deepcopy(msg))
            assert ours.encode(msg) == want
