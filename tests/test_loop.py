"""The step follows the state: one setpoint per complete new vehicle state, none on a repeated
or half one, the watchdog's step for a late one (the session alone, then the lock-step
harness, which steps it as the service does); only the messages the session uses are
decoded, still checked, while every packet is logged; and a setpoint goes out before it is
logged and before its row is made."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_faults import harness
from test_session import Driver, attitude, heartbeat, make_session, position, sent

from usv_companion.harness.lockstep import FROM_SERVICE, TO_SERVICE
from usv_companion.mavlink import control_step
from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import Sample, Send
from usv_companion.mavlink.session_settings import RECEIVED_IDS
from usv_companion.mavlink.signing import Signing
from usv_companion.mavlink.step_clock import MIN_SPACING_PERIODS, WATCHDOG_PERIODS
from usv_companion.mavlink.transport import MAX_HELD_BYTES, TlogWriter, UdpTransport
from usv_companion.mavlink.wire import BAD_PACKET, Wire
from usv_companion.results.replay import tlog_records
from usv_companion.service.clock import LEAD_S, ServiceClock
from usv_companion.service.companion import Service

OVERRIDE = "RC_CHANNELS_OVERRIDE"
STATE = ("GLOBAL_POSITION_INT", "ATTITUDE")


def test_one_setpoint_per_new_state_none_on_a_repeated_or_half_one() -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    assert s.phase == "engaged"
    h, t = s.h, d.t
    s.receive(heartbeat(True), t)
    # half a state: a position alone is not a complete new state
    s.receive(position(t, t - 10, t - 10), t)
    assert s.next_step_s() > t
    assert s.timer(t) == []
    # the attitude completes it: a step, now
    s.receive(attitude(t), t)
    assert s.next_step_s() <= t
    assert len(sent(s.timer(t), OVERRIDE)) == 1
    assert s.timer(t) == []  # once
    # the same state again (a duplicated datagram): rejected as out of order, no step
    later = t + MIN_SPACING_PERIODS * h
    s.receive(position(t, t - 10, t - 10), later)
    s.receive(attitude(t), later)
    assert s.counters.rejected["out of order"] == 2
    assert s.timer(later) == []
    # no new state: the watchdog steps once, WATCHDOG_PERIODS after the last step
    due = t + WATCHDOG_PERIODS * h
    assert s.next_step_s() == due
    assert s.timer(due - 0.1 * h) == []
    assert len(sent(s.timer(due), OVERRIDE)) == 1
    assert s.timer(due) == []


def stepped_on_a_state() -> tuple[Any, float, float]:
    """An engaged session that has just stepped on a new state: (session, that time, h)."""
    s = make_session()
    d = Driver(s)
    d.engage()
    t, h = d.t, s.h
    s.receive(heartbeat(True), t)
    s.receive(position(t, t - 10, t - 10), t)
    s.receive(attitude(t), t)
    assert len(sent(s.timer(t), OVERRIDE)) == 1
    return s, t, h


def test_a_new_state_sooner_than_the_spacing_waits_for_it() -> None:
    s, t, h = stepped_on_a_state()
    soon = t + 0.2 * h
    s.receive(position(soon, soon - 10, soon - 10), soon)
    s.receive(attitude(soon), soon)
    assert s.next_step_s() == t + MIN_SPACING_PERIODS * h
    assert s.timer(soon) == []
    assert len(sent(s.timer(t + MIN_SPACING_PERIODS * h), OVERRIDE)) == 1


def test_after_a_watchdog_step_a_new_state_steps_at_once() -> None:
    """Rover's 25 ms stream on its 20 ms loop leaves a 40 ms gap every 100 ms: at 50 Hz the
    watchdog steps 30 ms into it, and the state that comes 10 ms later steps on arrival,
    not a spacing after the watchdog's step; the next state, 20 ms on, too."""
    s, t, h = stepped_on_a_state()
    watchdog = t + WATCHDOG_PERIODS * h
    assert len(sent(s.timer(watchdog), OVERRIDE)) == 1  # no new state: the watchdog's step
    for late in (t + 2.0 * h, t + 3.0 * h):
        assert s.timer(late) == []  # nothing new yet
        s.receive(position(late, late - 10, late - 10), late)
        s.receive(attitude(late), late)
        assert s.next_step_s() <= late
        assert len(sent(s.timer(late), OVERRIDE)) == 1
    # and the spacing still holds between two steps on new states
    soon = t + 3.5 * h
    s.receive(position(soon, soon - 10, soon - 10), soon)
    s.receive(attitude(soon), soon)
    assert s.next_step_s() == pytest.approx(t + (3.0 + MIN_SPACING_PERIODS) * h)
    assert s.timer(soon) == []


def test_in_lock_step_each_setpoint_follows_a_complete_new_state(tmp_path: Path) -> None:
    h = harness(tmp_path, {})  # engaged
    h.log.clear()
    h.captured.clear()
    for _ in range(round(5.0 / h.h)):
        h.period(capture=True)
    seen: set[str] | None = None  # from the first setpoint on
    setpoints = 0
    for s in h.log:
        if s.direction == TO_SERVICE and s.msg.get_type() in STATE and seen is not None:
            seen.add(s.msg.get_type())
        elif s.direction == FROM_SERVICE and s.msg.get_type() == OVERRIDE:
            setpoints += 1
            assert seen in (None, set(STATE))  # a position and an attitude since the last
            seen = set()
    states = sum(1 for s in h.log if s.direction == TO_SERVICE and s.msg.get_type() == STATE[0])
    # and (the stream is steady) one for each, or one a period where the stream (Rover's
    # 40 Hz) is faster than the control rate
    assert setpoints >= min(states, round(5.0 / h.h)) - 1
    # a duplicate of the last state datagrams: no setpoint
    before = len(h.setpoints)
    last = [buf for buf in h.captured if buf[7] in (33, 30)][-2:]  # GPI, ATTITUDE ids
    assert len(last) == 2
    for buf in last:
        h.to_service(buf)
    assert len(h.setpoints) == before


# ------------------------------------------------------------- less work per message


def _packets(signing: Signing | None = None) -> list[bytes]:
    w = Wire(1, 1, signing)
    return [
        w.encode(mavlink.MAVLink_attitude_message(1000, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)),
        w.encode(mavlink.MAVLink_sys_status_message(*[0] * 13)),  # unused by the session
        w.encode(mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3)),
    ]


def test_only_used_messages_are_decoded_checked_and_every_packet_is_logged(
    tmp_path: Path,
) -> None:
    assert mavlink.MAVLINK_MSG_ID_SYS_STATUS not in RECEIVED_IDS
    att, status, hb = _packets()
    bad = bytearray(hb)
    bad[-1] ^= 0xFF  # a used message with a wrong CRC
    rejected: list[str] = []
    wire = Wire(0, 0, on_reject=rejected.append, wanted=RECEIVED_IDS)
    out = wire.decode(att + status + bytes(bad), datagram=True)
    assert [m.get_type() for m in out[:1]] == ["ATTITUDE"]
    assert out[1:] == [status]  # handed back raw, not decoded
    assert rejected == [BAD_PACKET]
    # a UDP transport hands on the decoded ones and logs all three (a byte stream, serial or
    # TCP, is decoded whole)
    got: list[Any] = []
    wire = Wire(0, 0, wanted=RECEIVED_IDS)
    tr = UdpTransport(got.append, TlogWriter(tmp_path / "t.tlog"), wire, stamp=lambda msg: 7)
    tr.datagram_received(att + status + hb, ("127.0.0.1", 9))
    tr.close()
    assert [m.get_type() for m in got] == ["ATTITUDE", "HEARTBEAT"]
    assert len(tlog_records((tmp_path / "t.tlog").read_bytes())) == 3


def test_a_used_message_with_a_bad_signature_is_still_refused() -> None:
    key = bytes(range(32))
    att, status, _ = _packets(Signing(key))
    forged = _packets(Signing(bytes(32)))[0]  # signed with another key
    rejected: list[str] = []
    wire = Wire(0, 0, Signing(key), rejected.append, wanted=RECEIVED_IDS)
    out = wire.decode(att + status + forged, datagram=True)
    assert [m.get_type() for m in out if not isinstance(m, bytes)] == ["ATTITUDE"]
    assert len(rejected) == 1 and rejected[0].startswith("signing:")


def test_a_framed_packet_decodes_as_pymavlinks_parser_decodes_it() -> None:
    key = bytes(range(32))
    for signing in (None, Signing(key)):
        att = _packets(signing)[0]
        direct = Wire(0, 0, Signing(key) if signing else None, wanted=RECEIVED_IDS)
        parsed = mavlink.MAVLink(None)
        parsed.robust_parsing = True
        (a,) = direct.decode(att, datagram=True)
        (b,) = parsed.parse_buffer(att)
        assert a.to_dict() == b.to_dict()
        assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf()) == att
        assert (a.get_srcSystem(), a.get_seq(), a.get_signed()) == (
            b.get_srcSystem(), b.get_seq(), b.get_signed())  # fmt: skip
    # an unknown incompat flag, or a length byte that does not match, is refused
    rejected: list[str] = []
    wire = Wire(0, 0, on_reject=rejected.append, wanted=RECEIVED_IDS)
    flagged = bytearray(_packets()[0])
    flagged[2] |= 0x02
    assert wire.decode(bytes(flagged), datagram=True) == []
    short = bytearray(_packets()[0])
    short[1] -= 1  # frames as a shorter packet: the rest does not frame, nothing decodes
    assert [m for m in wire.decode(bytes(short), datagram=True) if not isinstance(m, bytes)] == []
    assert rejected[0] == BAD_PACKET and len(rejected) >= 2


def test_a_setpoint_is_sent_before_its_tlog_record_is_written(tmp_path: Path) -> None:
    order: list[str] = []

    class Tlog(TlogWriter):
        def write(self, packet: bytes, t_us: int | None = None) -> int:
            order.append("tlog")
            return super().write(packet, t_us)

    class Udp:
        def sendto(self, buf: bytes, addr: Any) -> None:
            order.append("sendto")

        def close(self) -> None:
            pass

    tr = UdpTransport(lambda msg: None, Tlog(tmp_path / "t.tlog"), Wire(255, 190))
    tr._udp, tr.peer = Udp(), ("127.0.0.1", 9)  # type: ignore[assignment]
    msg = mavlink.MAVLink_rc_channels_override_message(1, 1, *[65535] * 8)
    assert tr.send(msg, 1234) == 0
    tr.close()
    assert order == ["sendto", "tlog"]
    ((t_us, packet),) = tlog_records((tmp_path / "t.tlog").read_bytes())
    assert t_us == 1234 and packet == bytes(msg.pack(mavlink.MAVLink(None, 255, 190)))


def test_a_steps_row_is_made_when_read_after_its_setpoint(monkeypatch: Any) -> None:
    made: list[dict[str, float]] = []

    def sample_row(*args: Any) -> dict[str, float]:
        made.append(row := real(*args))
        return row

    real = control_step.sample_row
    monkeypatch.setattr(control_step, "sample_row", sample_row)
    s = make_session()
    d = Driver(s)
    d.engage()
    t = d.t
    s.receive(position(t, t - 10, t - 10), t)
    s.receive(attitude(t), t)
    events = s.timer(t)
    n = len(made)
    first = next(i for i, e in enumerate(events) if isinstance(e, Sample))
    assert isinstance(events[first - 1], Send) and events[first - 1].msg.get_type() == OVERRIDE
    assert len(made) == n  # not made by the step
    step_ns = events[first].step_ns
    assert step_ns > 0 and len(made) == n  # nor by reading the step's time
    row = events[first].row
    assert row["step_ns"] == step_ns
    assert list(row) == list(SAMPLE_COLUMNS) and row["t"] == s.last_sample["t"]
    assert events[first].row is row and len(made) == n + 1  # made once
    assert Sample(dict(row)) == events[first]


def test_the_soak_clock_keeps_the_simulated_time_of_the_sitl() -> None:
    wall = [0.0]
    clock = ServiceClock(10.0, follow=True, monotonic=lambda: wall[0])
    lead = round(LEAD_S * 1e6)
    wall[0] = 0.1
    assert clock.heard(5.0) == 1_000_000  # the autopilot's 5 s is our 1 s from now on
    wall[0] = 0.5  # the SITL not scheduled: nothing heard for 0.4 s of wall time (4 s x 10)
    assert clock.now_us() == 1_000_000 + lead  # held just past the simulated time heard
    wall[0] = 0.6
    assert clock.heard(5.05) == 1_050_000 + lead  # and on with the simulation
    wall[0] = 2.0  # the service not scheduled: the SITL's messages queued meanwhile
    assert clock.heard(19.0) == 15_000_000 + lead  # caught up at once
    plain = ServiceClock(10.0, monotonic=lambda: wall[0])
    wall[0] = 3.0
    assert plain.heard(1.0) == 10_000_000  # without `follow`: the scaled monotonic clock


class _Socket:
    """A UDP socket that keeps what is written to it."""

    def __init__(self) -> None:
        self.datagrams: list[bytes] = []

    def sendto(self, buf: bytes, addr: Any) -> None:
        self.datagrams.append(buf)

    def close(self) -> None:
        pass


def _udp(tmp_path: Path) -> tuple[UdpTransport, _Socket]:
    tr = UdpTransport(lambda msg: None, TlogWriter(tmp_path / "t.tlog"), Wire(255, 190))
    sock = _Socket()
    tr._udp, tr.peer = sock, ("127.0.0.1", 9)  # type: ignore[assignment]
    return tr, sock


def _named(i: int) -> Any:
    return mavlink.MAVLink_named_value_float_message(i, f"v{i}".encode(), float(i))


def test_held_packets_go_out_in_one_datagram_that_parses_as_each(tmp_path: Path) -> None:
    tr, sock = _udp(tmp_path)
    logged_after: list[int] = []  # datagrams written when each record was logged
    assert tr.tlog is not None
    log_write = tr.tlog.write

    def write(packet: bytes, t_us: int | None = None) -> int:
        logged_after.append(len(sock.datagrams))
        return log_write(packet, t_us)

    tr.tlog.write = write  # type: ignore[method-assign]
    for i in range(6):
        tr.hold(_named(i), 10 + i)
    assert sock.datagrams == [] and logged_after == []  # logged once written, not before
    assert tr.flush() == list(range(6))  # their tlog records
    assert logged_after == [1] * 6
    ((datagram,),) = [sock.datagrams]
    parsed = mavlink.MAVLink(None).parse_buffer(datagram)
    assert [(m.name, m.value) for m in parsed] == [(f"v{i}", float(i)) for i in range(6)]
    assert tr.flush() == []  # nothing held: nothing written
    assert len(sock.datagrams) == 1
    # a packet sent at once goes after those held before it; flush tells of those
    tr.hold(_named(6))
    assert tr.send(_named(7)) == 7
    assert [m.name for d in sock.datagrams[1:] for m in mavlink.MAVLink(None).parse_buffer(d)] \
        == ["v6", "v7"] and len(sock.datagrams) == 3  # fmt: skip
    assert tr.flush() == [6]
    tr.close()
    records = tlog_records((tmp_path / "t.tlog").read_bytes())
    assert len(records) == 8  # each packet logged, the held ones with the time given
    assert [t for t, _ in records[:6]] == [10 + i for i in range(6)]


def test_held_packets_never_make_a_datagram_over_the_cap(tmp_path: Path) -> None:
    tr, sock = _udp(tmp_path)
    n = 3 * MAX_HELD_BYTES // len(tr.wire.encode(_named(0))) + 5
    for i in range(n):
        tr.hold(_named(i))
    assert tr.flush() == list(range(n))  # those written on the way too
    assert len(sock.datagrams) >= 3
    assert max(len(d) for d in sock.datagrams) <= MAX_HELD_BYTES
    got = [m.value for d in sock.datagrams for m in mavlink.MAVLink(None).parse_buffer(d)]
    assert got == [float(i) for i in range(n)]  # none lost, in order
    tr.close()


def test_a_steps_setpoint_goes_alone_and_its_telemetry_in_one_datagram(tmp_path: Path) -> None:
    s = make_session()
    d = Driver(s)
    d.engage()
    t = d.t + 1.0  # the telemetry is due
    s.receive(position(t, t - 10, t - 10), t)
    s.receive(attitude(t), t)
    events = s.timer(t)
    kinds = [e.msg.get_type() for e in events if isinstance(e, Send)]
    assert kinds[0] == OVERRIDE and kinds.count("NAMED_VALUE_FLOAT") == 6
    assert isinstance(events[0], Send) and not isinstance(events[1], Send)
    assert all(isinstance(e, Send) for e in events[2:])  # the rest, the heartbeat among them

    told: list[tuple[int, int]] = []  # (message id, datagrams written when told)

    class Probe:
        def received(self, msg_id: int) -> None: ...

        def tick(self) -> None: ...

        def sent(self, msg_id: int) -> None:
            told.append((msg_id, len(sock.datagrams)))

    seen: list[tuple[str, int]] = []  # (event, datagrams written when observed)

    def observe(ev: Any) -> None:
        seen.append((type(ev).__name__, len(sock.datagrams)))

    svc = Service(s, "udpin:127.0.0.1:0", probe=Probe(), observers=(observe,))
    svc.transport, sock = _udp(tmp_path)
    told_when_logged: list[int] = []
    assert svc.transport.tlog is not None
    log_write = svc.transport.tlog.write

    def write(packet: bytes, t_us: int | None = None) -> int:
        told_when_logged.append(len(told))
        return log_write(packet, t_us)

    svc.transport.tlog.write = write  # type: ignore[method-assign]
    svc._dispatch(events)
    # each datagram's messages are logged once the probe has heard of them (its latency
    # ends at the write, not after the log)
    assert told_when_logged == [1] + [len(events) - 1] * (len(events) - 2)
    assert seen[:2] == [("Send", 0), ("Sample", 1)]  # the setpoint is out before the sample
    parsed = [[m.get_type() for m in mavlink.MAVLink(None).parse_buffer(x)] for x in sock.datagrams]
    assert parsed == [[OVERRIDE], kinds[1:]]
    # the probe hears of each message once it is written, not before
    assert told[0] == (mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE, 1)
    assert told[1:] == [(e.msg.get_msgId(), 2) for e in events[2:]]
    svc.transport.close()
