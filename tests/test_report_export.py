"""`report` and `export --mcap` on service run folders.

Most tests read one run folder made without a socket: the lock-step harness
(`usv_companion.harness.lockstep`) flies the e2e mission past a ship crossing at 1 m/s,
reported over AIS; the service's own log code (`Service._open_logs`, `_dispatch`) writes
mission.yaml and controller.csv from the session's samples, and the tlog is written here
from what the harness recorded, in both directions, stamped with the simulated time plus an
offset (not a UNIX time: the stamps are read as they are). The expectations are independent
of the code under test: pymavlink's own tlog reader (`mavutil`), the CSV parsed with the
standard library, the harness's ground truth. One e2e test runs `demo` and reads its folder.
"""

from __future__ import annotations

import asyncio
import csv
import json
import shutil
import struct
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_service_e2e import mission_file

from usv_companion.demo import fly_mission
from usv_companion.harness.lockstep import FROM_SERVICE, TO_SERVICE, Harness
from usv_companion.mavlink.events import Sample
from usv_companion.mavlink.wire import for_log
from usv_companion.results import folder as run_folder
from usv_companion.results.folder import open_run, parse_tlog
from usv_companion.results.metrics import active_intervals
from usv_companion.results.service_run import run_result
from usv_companion.service.companion import Service
from usv_companion.settings.mission import Mission, load_mission

mcap_reader = pytest.importorskip("mcap.reader")

SHIP = {"name": "ship", "r_min_m": 5.0, "position_m": [0.0, -25.0], "velocity_mps": [0.0, 1.0],
        "mmsi": 235000009}  # fmt: skip
#: Engaged trajectory time flown (s): past the closest approach (about 25 s).
FLOWN_S = 36.0
#: tlog stamps: simulated time + this (µs); far from any UNIX time of today.
STAMP_OFFSET_US = 123_456_789


class Recorder(Harness):
    """The harness, with the service's CSV and mission writers on the session's events."""

    def __init__(self, mission: Mission, out: Path) -> None:
        super().__init__(mission, record=True)
        self.service = Service(self.session, "udpin:127.0.0.1:9", out, mission=mission)
        self.tlog = self.service._open_logs()

    def _service_events(self, events: list[Any]) -> None:
        self.service._dispatch([ev for ev in events if isinstance(ev, Sample)])
        super()._service_events(events)

    def close(self, out: Path) -> None:
        """Close the service's files and write the tlog of what was seen."""
        assert self.tlog is not None
        self.tlog.close()
        self.service._close_logs()
        with (out / "mavlink.tlog").open("wb") as f:
            for s in self.log:
                if s.direction in (TO_SERVICE, FROM_SERVICE):
                    stamp = round(s.t * 1e6) + STAMP_OFFSET_US
                    f.write(struct.pack(">Q", stamp) + for_log(bytes(s.msg.get_msgbuf())))


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    """(service run folder, ground truth by column) of one lock-step run."""
    tmp = tmp_path_factory.mktemp("lockstep")
    path = mission_file(
        tmp, targets=[SHIP], sim={"physics_hz": 200.0, "rate_hz": 20.0},
        sitl={"ais_interval_s": 1.0},
    )  # fmt: skip
    out = tmp / "service"
    h = Recorder(load_mission(path), out)
    h.engage()
    t_engaged = h.sim.t
    h.run_until(t_engaged + FLOWN_S)
    h.close(out)
    g = np.array(h.truth)
    return out, {name: g[:, i] for i, name in enumerate(h.sim.columns)}


def csv_columns(path: Path) -> dict[str, list[float]]:
    """controller.csv parsed by the standard library."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def mavutil_counts(path: Path) -> tuple[Counter[str], list[Any]]:
    """Messages per type, and the messages, as pymavlink's tlog reader decodes them."""
    # imported here: mavutil fixes its default dialect at import from $MAVLINK20, which
    # test_sitl sets before importing it; an import at collection would come first
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    msgs = []
    while (m := conn.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            msgs.append(m)
    conn.close()
    return Counter(m.get_type() for m in msgs), msgs


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------------------ report


def test_report_summary_and_figures_come_from_the_run(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    run_dir, _ = lockstep_run
    ctrl = csv_columns(run_dir / "controller.csv")
    out = tmp_path / "rep"
    r = run_cli("report", str(run_dir), "--out", str(out), "--json")
    assert r.code == 0, r.err
    summary = json.loads(r.out)
    assert summary["samples"] == len(ctrl["t"]) > FLOWN_S * 10
    assert summary["min_distance_m"] == round(min(ctrl["nearest_distance"]), 4)
    assert summary["min_clearance_m"] == round(min(ctrl["nearest_distance"]) - 5.0, 4)
    assert summary["max_tracking_error_m"] == round(max(ctrl["tracking_error"]), 4)
    t, on = np.array(ctrl["t"]), np.array(ctrl["filter_active"]) > 0
    assert summary["filter_active_intervals_s"] == active_intervals(t, on) != []
    assert summary["control_rate_hz"] == 20.0 and summary["notes"] == []
    for name in ("trajectory.png", "timeseries.png"):
        png = (out / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    # the figures' series are the CSV's (timeseries.csv holds what was drawn)
    with (out / "timeseries.csv").open() as f:
        drawn = list(csv.DictReader(f))
    assert len(drawn) == len(ctrl["t"])
    for col in ("x", "y", "x_d", "tau_psi", "nearest_distance"):
        assert [float(d[col]) for d in drawn] == pytest.approx(ctrl[col], rel=1e-5, abs=1e-9)


def test_report_places_the_ship_where_the_service_saw_it(
    lockstep_run: tuple[Path, dict[str, np.ndarray]],
) -> None:
    """The ship's track is rebuilt from the tlog's AIS reports: at each sample the boat's
    distance to it is the controller's nearest_distance, and it lies on the true track."""
    run_dir, truth = lockstep_run
    res = run_result(open_run(run_dir))
    ship = res.target_paths["ship"]
    s = res.series
    seen = np.isfinite(ship[:, 0])
    assert seen.mean() > 0.9  # from the first AIS report on
    d = np.hypot(s["x"] - ship[:, 0], s["y"] - ship[:, 1])
    assert np.max(np.abs(d - s["nearest_distance"])[seen]) < 0.01
    # truth: the ship at the physics step nearest to each sample's position
    k = np.array([np.argmin(np.hypot(truth["x"] - x, truth["y"] - y))
                  for x, y in zip(s["x"][seen], s["y"][seen], strict=True)])  # fmt: skip
    err = np.hypot(truth["tgt0_x"][k] - ship[seen, 0], truth["tgt0_y"][k] - ship[seen, 1])
    # AIS_VESSEL.tslc is whole seconds: a report is up to 1 s older than it says (1 m here)
    assert np.max(err) < 1.2 and np.median(err) < 0.7
    assert res.r_min == {"ship": 5.0}


def test_report_reads_what_is_whole_of_cut_files(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    run = copy_run(lockstep_run[0], tmp_path / "run")
    rows = len(csv_columns(run / "controller.csv")["t"])
    with (run / "controller.csv").open("r+b") as f:
        f.truncate(len(f.read()) - 7)
    with (run / "mavlink.tlog").open("r+b") as f:
        f.truncate(len(f.read()) - 5)
    r = run_cli("report", str(run), "--no-plots", "--json")
    assert r.code == 0, r.err
    notes = json.loads(r.out)["notes"]
    assert json.loads(r.out)["samples"] == rows - 1
    assert any("controller.csv: the last row is cut" in n for n in notes)
    assert any("mavlink.tlog: the last record is cut" in n for n in notes)
    assert "note: controller.csv: the last row is cut" in r.err
    assert (run / "report" / "summary.json").is_file()


def test_report_of_a_run_whose_tlog_is_empty_says_what_it_lacks(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    run = copy_run(lockstep_run[0], tmp_path / "run")
    (run / "mavlink.tlog").write_bytes(b"")
    r = run_cli("report", str(run), "--no-plots", "--json")
    assert r.code == 0, r.err
    summary = json.loads(r.out)
    assert summary["notes"] == [
        "mavlink.tlog: the samples' setpoints are not in it: no reported targets, and the "
        "samples' times are their trajectory times"
    ]
    assert summary["min_distance_m"] == round(
        min(csv_columns(run / "controller.csv")["nearest_distance"]), 4
    )
    assert summary["min_clearance_m"] == round(summary["min_distance_m"] - 5.0, 4)
    assert run_result(open_run(run)).target_paths == {}


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("empty folder", "is not a service or demo run folder"),
        ("no such folder", "no such folder"),
        ("no mission.yaml", "no mission.yaml"),
        ("no mavlink.tlog", "no mavlink.tlog"),
        ("never engaged", "the service never engaged"),
        ("bad csv header", "not a controller log (no column"),
    ],
)
def test_report_errors_are_one_line(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path,
    damage: str, message: str,
) -> None:  # fmt: skip
    run = tmp_path / "run"
    if damage == "empty folder":
        run.mkdir()
    elif damage != "no such folder":
        copy_run(lockstep_run[0], run)
    if damage.startswith("no ") and damage != "no such folder":
        (run / damage[3:]).unlink()
    if damage == "never engaged":
        header = (run / "controller.csv").read_text().split("\n")[0]
        (run / "controller.csv").write_text(header + "\n")
    if damage == "bad csv header":
        (run / "controller.csv").write_text("t,x\n1,2\n")
    r = run_cli("report", str(run), "--no-plots")
    assert r.code == 2
    assert r.err.startswith("error: ") and message in r.err and r.err.count("\n") == 1


def test_report_accepts_a_demo_top_folder(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    top = tmp_path / "demo"
    copy_run(lockstep_run[0], top / "service")
    r = run_cli("report", str(top), "--no-plots", "--json")
    assert r.code == 0, r.err
    assert json.loads(r.out)["run_dir"] == str(top / "service")
    assert (top / "report" / "summary.json").is_file()


# ------------------------------------------------------------------------------ export


def read_mcap(path: Path) -> tuple[dict[str, list[Any]], dict[str, Any]]:
    """Messages by topic ((log_time, decoded JSON)), and the schema of each topic."""
    by_topic: dict[str, list[Any]] = {}
    schemas: dict[str, Any] = {}
    with path.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            schemas[channel.topic] = json.loads(schema.data)
            by_topic.setdefault(channel.topic, []).append(
                (message.log_time, json.loads(message.data))
            )
        summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in by_topic.values())
    return by_topic, schemas


def test_export_holds_every_message_and_every_sample(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    run_dir, _ = lockstep_run
    out = tmp_path / "run.mcap"
    r = run_cli("export", str(run_dir), "--mcap", "--out", str(out))
    assert r.code == 0, r.err
    by_topic, schemas = read_mcap(out)
    expected, msgs = mavutil_counts(run_dir / "mavlink.tlog")
    got: Counter[str] = Counter()
    for topic, items in by_topic.items():
        if topic.startswith("/mavlink/"):
            got[topic.rsplit("/", 1)[-1]] += len(items)
    assert got == expected
    assert "/mavlink/from_service/RC_CHANNELS_OVERRIDE" in by_topic
    assert "/mavlink/to_service/AIS_VESSEL" in by_topic
    # the first AIS report round-trips, logged at its tlog stamp
    first_ais = next(m for m in msgs if m.get_type() == "AIS_VESSEL")
    when, ais = by_topic["/mavlink/to_service/AIS_VESSEL"][0]
    assert (ais["MMSI"], ais["lat"], ais["lon"], ais["COG"]) == (
        first_ais.MMSI, first_ais.lat, first_ais.lon, first_ais.COG,
    )  # fmt: skip
    assert when / 1e9 == pytest.approx(first_ais._timestamp, abs=2e-6)
    assert when < 1e15  # the stamps as written (simulated time + offset), not a wall time
    assert ais["header"]["srcComponent"] == 1
    text = by_topic["/mavlink/from_service/STATUSTEXT"][0][1]["text"]
    assert text == next(m.text for m in msgs if m.get_type() == "STATUSTEXT"
                        and m.get_srcComponent() == 191)  # fmt: skip
    # every field of a message is in its schema
    for topic, items in by_topic.items():
        assert set(items[0][1]) <= set(schemas[topic]["properties"]), topic
    # the controller channel: one message per CSV row, values as in the CSV
    ctrl = csv_columns(run_dir / "controller.csv")
    rows = by_topic["/controller"]
    assert len(rows) == len(ctrl["t"])
    assert [row["tau_x"] for _, row in rows] == ctrl["tau_x"]
    assert [row["nearest_distance"] for _, row in rows] == ctrl["nearest_distance"]
    # logged on the tlog's clock: each sample at the stamp of the setpoint sent for it
    times = [w for w, _ in rows]
    setpoints = {w for w, _ in by_topic["/mavlink/from_service/RC_CHANNELS_OVERRIDE"]}
    assert times == sorted(times) and len(set(times)) == len(times)
    assert set(times) <= setpoints


def test_export_of_a_cut_tlog_and_an_empty_run(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any, tmp_path: Path
) -> None:
    run = copy_run(lockstep_run[0], tmp_path / "run")
    whole, _ = mavutil_counts(run / "mavlink.tlog")
    with (run / "mavlink.tlog").open("r+b") as f:
        f.truncate(len(f.read()) - 3)
    header = (run / "controller.csv").read_text().split("\n")[0]
    (run / "controller.csv").write_text(header + "\n")
    r = run_cli("export", str(run), "--mcap", "--json")
    assert r.code == 0, r.err
    written = json.loads(r.out)
    assert written["mavlink_messages"] == sum(whole.values()) - 1
    assert written["controller_samples"] == 0
    assert "the last record is cut" in r.err
    by_topic, _ = read_mcap(run / "run.mcap")
    assert sum(len(v) for v in by_topic.values()) == sum(whole.values()) - 1


def test_export_without_the_mcap_package_says_what_to_install(
    lockstep_run: tuple[Path, dict[str, np.ndarray]], run_cli: Any,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.delitem(sys.modules, "usv_companion.results.mcap", raising=False)
    monkeypatch.setitem(sys.modules, "mcap.writer", None)
    r = run_cli("export", str(lockstep_run[0]), "--mcap")
    assert r.code == 2
    assert "pip install 'usv-companion[export]'" in r.err and r.err.count("\n") == 1


# ------------------------------------------------------------------------------ tlog


def test_tlog_records_of_both_versions_and_a_signed_one() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3)
    v2 = bytes(hb.pack(mav))
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = 1
    signed = bytes(mavlink.MAVLink_system_time_message(5, 6).pack(mav))
    v1 = bytes(hb.pack(mavlink.MAVLink(None, srcSystem=2, srcComponent=191, use_native=False),
                       force_mavlink1=True))  # fmt: skip
    assert v1[0] == 0xFE and signed[2] & 1
    data = b"".join(struct.pack(">Q", 7 + i) + p for i, p in enumerate((v2, signed, v1)))
    tlog = parse_tlog(data + struct.pack(">Q", 99) + v2[:5])
    assert [(r.stamp_us, r.msg.get_type(), r.direction) for r in tlog.records] == [
        (7, "HEARTBEAT", run_folder.TO_SERVICE),
        (8, "SYSTEM_TIME", run_folder.TO_SERVICE),
        (9, "HEARTBEAT", run_folder.FROM_SERVICE),
    ]
    assert tlog.cut_bytes == 13 and "the last record is cut (13 bytes)" in tlog.notes[0]
    garbage = parse_tlog(data + struct.pack(">Q", 99) + b"\x00" * 20)
    assert len(garbage.records) == 3 and "no packet at byte" in garbage.notes[0]
    bad_crc = v2[:-1] + bytes([v2[-1] ^ 0xFF])
    tlog = parse_tlog(data + struct.pack(">Q", 99) + bad_crc + struct.pack(">Q", 100) + v2)
    assert [r.stamp_us for r in tlog.records] == [7, 8, 9, 100] and tlog.undecodable == 1
    assert tlog.notes == ["mavlink.tlog: 1 packets could not be decoded"]


# ------------------------------------------------------------------------------ demo


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One demo run (`demo.fly_mission`: SITL + service + pilot over loopback, all stopped
    when it returns), its service folder in `service/` as `demo` leaves it."""
    tmp = tmp_path_factory.mktemp("demo")
    path = mission_file(tmp, targets=[SHIP], sim={"duration_s": 30.0},
                        sitl={"ais_interval_s": 1.0})  # fmt: skip
    out = tmp / "run"
    asyncio.run(fly_mission(path, load_mission(path), out, speedup=4.0))
    return out


@pytest.mark.e2e
def test_report_and_export_of_a_demo_run(demo_run: Path, run_cli: Any) -> None:
    r = run_cli("report", str(demo_run), "--json")
    assert r.code == 0, r.err
    summary = json.loads(r.out)
    ctrl = csv_columns(demo_run / "service" / "controller.csv")
    assert summary["min_distance_m"] == round(min(ctrl["nearest_distance"]), 4)
    assert {p.name for p in (demo_run / "report").glob("*.png")} == {
        "trajectory.png", "timeseries.png"
    }  # fmt: skip
    res = run_result(open_run(demo_run))
    ship = res.target_paths["ship"]
    seen = np.isfinite(ship[:, 0])
    d = np.hypot(res.series["x"] - ship[:, 0], res.series["y"] - ship[:, 1])
    assert np.max(np.abs(d - res.series["nearest_distance"])[seen]) < 0.02
    r = run_cli("export", str(demo_run), "--mcap", "--json")
    assert r.code == 0, r.err
    by_topic, _ = read_mcap(demo_run / "run.mcap")
    expected, _ = mavutil_counts(demo_run / "service" / "mavlink.tlog")
    assert sum(len(v) for t, v in by_topic.items() if t != "/controller") == sum(
        expected.values()
    )
    assert len(by_topic["/controller"]) == len(ctrl["t"])
