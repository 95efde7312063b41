"""The live page without a browser: its state, its feed from a session, its HTTP/SSE server
over real sockets on 127.0.0.1, its mission keys and the BlueOS endpoint."""

from __future__ import annotations

import asyncio
import json
import math
import re
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any
from urllib.parse import urljoin, urlsplit

import pytest
import yaml

from usv_companion import assemble, cli
from usv_companion.harness.pilot import free_udp_port
from usv_companion.live.blueos import register_service
from usv_companion.live.feed import LiveFeed, page_info, robust_safety
from usv_companion.live.server import LiveError, LiveServer, operator_token, static_file
from usv_companion.live.state import CHANNELS, LiveState, LiveTarget, clearance
from usv_companion.live.view import LiveView, serve_with
from usv_companion.mavlink.control_step import SAMPLE_COLUMNS
from usv_companion.mavlink.events import Notice, Sample
from usv_companion.schema import dump
from usv_companion.settings.mission import Mission, MissionError, load_mission, parse_mission
from usv_companion.settings.service import LiveConfig

REPO = Path(__file__).resolve().parents[1]
CASE_B = REPO / "config" / "case_b.yaml"
TOKEN = "s3cret-operator"


def row(t: float, x: float = 0.0, y: float = 0.0, **kw: float) -> dict[str, float]:
    """A controller.csv row: every column 0 but those given."""
    r = dict.fromkeys(SAMPLE_COLUMNS, 0.0)
    r.update(t=t, x=x, y=y, **kw)
    return r


# ----------------------------------------------------------------------------- state


def test_state_keeps_a_bounded_history_and_sends_only_new_samples() -> None:
    st = LiveState({"mission": "m"}, max_samples=5)
    for k in range(8):
        st.add_sample(row(0.1 * k, x=float(k)))
    full = st.snapshot()
    assert full["count"] == 8 and full["info"] == {"mission": "m"}
    xs = [s[CHANNELS.index("x")] for s in full["samples"]]
    assert xs == [3.0, 4.0, 5.0, 6.0, 7.0]  # the newest 5
    st.add_sample(row(0.8, x=8.0))
    st.add_sample(row(0.9, x=9.0))
    delta = st.snapshot(since=8)
    assert "info" not in delta and delta["count"] == 10
    assert [s[CHANNELS.index("x")] for s in delta["samples"]] == [8.0, 9.0]
    assert st.snapshot(since=10)["samples"] == []
    assert len(st.snapshot(since=0)["samples"]) == 5  # never more than held


def test_state_derives_clearance_and_switching_and_writes_no_infinity() -> None:
    st = LiveState({}, max_samples=10)
    st.add_sample(row(0.0, x=3.0, y=4.0, I=2.0, J=0.5))  # no targets yet
    st.set_targets([LiveTarget("a", "planned", 0.0, 0.0, 0.0, 0.0, r_min=2.0),
                    LiveTarget("b", "ais", 3.0, 10.0, 0.0, 0.0, r_min=1.0)])  # fmt: skip
    st.add_sample(row(0.1, x=3.0, y=4.0, I=0.5, J=2.0))
    snap = st.snapshot()
    c, s = CHANNELS.index("clearance"), CHANNELS.index("switching")
    assert snap["samples"][0][c] is None  # inf: no target
    assert snap["samples"][1][c] == pytest.approx(3.0)  # 5 m from a, r_min 2
    assert [r[s] for r in snap["samples"]] == [1.5, -1.5]
    json.dumps(snap, allow_nan=False)  # valid JSON for the browser
    assert clearance(3.0, 9.0, st.targets) == pytest.approx(0.0)  # on b's circle


def test_state_keeps_the_latest_notices() -> None:
    st = LiveState({}, max_samples=1)
    for k in range(20):
        st.add_notice(6, f"n{k}", None if k < 10 else float(k))
    notices = st.snapshot()["notices"]
    assert [n["text"] for n in notices][-1] == "n19" and len(notices) == 12
    assert notices[-1]["t"] == 19.0 and notices[-1]["n"] == 20


def test_state_refuses_an_empty_history() -> None:
    with pytest.raises(ValueError):
        LiveState({}, max_samples=0)


# ------------------------------------------------------------------------------ feed


def planned_case_b() -> Mission:
    """Case B with its target planned (known motion, no reports), not reported by AIS."""
    data = dump(load_mission(CASE_B))
    data["targets"][0]["mmsi"] = None
    return parse_mission(data)


def test_feed_names_the_targets_and_draws_the_robust_circles() -> None:
    mission = planned_case_b()
    session = assemble.session(mission)
    st = LiveState({}, max_samples=100)
    feed = LiveFeed(session, st, clock=lambda: 0.0, safety=robust_safety(mission))
    feed(Sample(row(2.0, x=-20.0, y=-20.0, nearest_distance=1.0)))
    feed(Notice(4, "a warning"))
    feed.refresh()
    snap = st.snapshot()
    (tg,) = snap["targets"]
    vessel = mission.targets[0]  # case B: on x0 = 0, y0 = t - 25 at 1 m/s east
    assert tg["name"] == vessel.name and tg["kind"] == "planned"
    assert (tg["x"], tg["y"], tg["vy"]) == pytest.approx((0.0, -23.0, 1.0))
    assert tg["r_min"] == vessel.r_min_m
    assert tg["r_min"] < tg["guard_radius"] < tg["plan_radius"]
    assert snap["notices"][0]["text"] == "a warning" and snap["notices"][0]["t"] is None
    assert snap["engagement"]["phase"] == "idle"
    assert "waiting for the autopilot" in snap["engagement"]["status"]


def test_an_error_in_the_feed_stops_the_feed_not_the_service(
    caplog: pytest.LogCaptureFixture,
) -> None:
    st = LiveState({}, max_samples=10)
    feed = LiveFeed(assemble.session(planned_case_b()), st, clock=lambda: 0.0)
    broken = row(0.0)
    del broken["x"]
    feed(Sample(broken))  # does not raise into the service's dispatch
    feed(Sample(row(0.1)))
    assert feed.failed and st.count == 0
    assert "live page: the feed failed" in caplog.text


def test_feed_without_robust_mode_draws_r_min_only() -> None:
    mission = planned_case_b().with_safety_mode("paper")
    assert robust_safety(mission) is None
    st = LiveState({}, max_samples=10)
    LiveFeed(assemble.session(mission), st, clock=lambda: 0.0)(Sample(row(0.0, x=-25, y=-25)))
    (tg,) = st.snapshot()["targets"]
    assert tg["guard_radius"] is None and tg["plan_radius"] is None


def test_page_info_has_the_limits_and_the_planned_path() -> None:
    mission = load_mission(CASE_B)
    info = page_info(mission, mission.trajectory.build(), control=False)
    assert info["tau_x_max_n"] == mission.vehicle.tau_x_max_n
    assert info["path"][0] == pytest.approx((-25.0, -25.0))  # x_d = y_d = t - 25
    assert info["path"][-1] == pytest.approx((25.0, 25.0))  # at duration_s = 50
    assert info["control"] is False


def test_operator_pause_pauses_and_continues_the_session() -> None:
    session = assemble.session(load_mission(CASE_B))
    session.operator_pause(True)
    assert session.status()["paused"] is True
    texts = [e.text for e in session.tick(100.0) if isinstance(e, Notice)]
    assert texts == ["paused by ground station"]
    session.operator_pause(False)
    assert session.status()["paused"] is False


# ------------------------------------------------------------------------ mission keys


def mission_with_live(**live: Any) -> dict[str, Any]:
    data = dump(load_mission(CASE_B))
    data["live"] = live
    return data


@pytest.mark.parametrize(
    ("live", "message"),
    [
        ({"address": "localhost"}, "live.address: not an IP address"),
        ({"port": 70000}, "live.port"),
        ({"rate_hz": 1}, "live.rate_hz"),
        ({"token": "short"}, "live.token: an operator token has at least 8"),
        ({"token": TOKEN, "token_file": "t"}, "live.token_file: give either"),
        ({"colour": "red"}, "live.colour"),
    ],
)
def test_bad_live_keys_are_one_line_errors(live: dict[str, Any], message: str) -> None:
    with pytest.raises(MissionError) as e:
        parse_mission(mission_with_live(**live), "m.yaml")
    assert message in str(e.value) and "\n" not in str(e.value)


def test_the_operator_token_from_a_file(tmp_path: Path) -> None:
    f = tmp_path / "token"
    f.write_text(TOKEN + "\nignored\n")
    assert operator_token(LiveConfig(token_file=str(f))) == TOKEN
    assert operator_token(LiveConfig(token=TOKEN)) == TOKEN
    assert operator_token(LiveConfig()) is None
    f.write_text("short\n")
    with pytest.raises(LiveError, match="at least 8"):
        operator_token(LiveConfig(token_file=str(f)))
    with pytest.raises(LiveError, match="cannot read"):
        operator_token(LiveConfig(token_file=str(tmp_path / "missing")))


# ---------------------------------------------------------------------------- server


async def request(
    port: int, method: str, path: str, headers: dict[str, str] | None = None
) -> tuple[int, dict[str, str], bytes]:
    """One HTTP/1.1 request; (status, lower-case headers, body)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    lines = [
        f"{method} {path} HTTP/1.1",
        "Host: x",
        *(f"{k}: {v}" for k, v in (headers or {}).items()),
    ]
    writer.write(("\r\n".join(lines) + "\r\n\r\n").encode())
    await writer.drain()
    data = await asyncio.wait_for(reader.read(), 10)
    writer.close()
    head, _, body = data.partition(b"\r\n\r\n")
    status_line, *header_lines = head.decode().split("\r\n")
    hdrs = {k.lower(): v.strip() for k, _, v in (h.partition(":") for h in header_lines)}
    return int(status_line.split()[1]), hdrs, body


class Paused:
    def __init__(self) -> None:
        self.calls: list[bool] = []

    def __call__(self, pause: bool) -> None:
        self.calls.append(pause)


@pytest.fixture
async def server() -> Any:
    st = LiveState({"mission": "test"}, max_samples=100)
    for k in range(3):
        st.add_sample(row(0.1 * k, x=float(k)))
    paused = Paused()
    srv = LiveServer(st, LiveConfig(port=0, rate_hz=50), pause=paused, token=TOKEN,
                     register=register_service())  # fmt: skip
    await srv.start()
    srv.paused = paused  # type: ignore[attr-defined]
    yield srv
    await srv.close()


async def test_the_page_and_its_assets_are_served(server: LiveServer) -> None:
    status, hdrs, body = await request(server.port, "GET", "/")
    assert status == 200 and hdrs["content-type"].startswith("text/html")
    assert body == static_file("index.html") and b"<title>" in body
    for path, kind in (("/live.js", "text/javascript"), ("/live.css", "text/css")):
        status, hdrs, body = await request(server.port, "GET", path + "?v=1")
        assert status == 200 and hdrs["content-type"].startswith(kind) and len(body) > 100
    status, _, body = await request(server.port, "GET", "/api/state")
    snap = json.loads(body)
    assert status == 200 and snap["count"] == 3 and snap["info"] == {"mission": "test"}


async def test_unknown_paths_are_404_and_wrong_methods_405(server: LiveServer) -> None:
    assert (await request(server.port, "GET", "/nope"))[0] == 404
    assert (await request(server.port, "GET", "/static/live.js"))[0] == 404
    assert (await request(server.port, "POST", "/api/state"))[0] == 405
    assert (await request(server.port, "GET", "/api/pause"))[0] == 405


async def test_a_garbled_request_is_400(server: LiveServer) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    writer.write(b"HELLO\r\n\r\n")
    data = await asyncio.wait_for(reader.read(), 10)
    writer.close()
    assert data.startswith(b"HTTP/1.1 400")


async def test_the_operator_token_is_refused_and_accepted(server: LiveServer) -> None:
    paused = server.paused  # type: ignore[attr-defined]
    assert (await request(server.port, "POST", "/api/pause"))[0] == 401
    wrong = {"X-Operator-Token": TOKEN + "x"}
    assert (await request(server.port, "POST", "/api/pause", wrong))[0] == 401
    assert paused.calls == []
    ok = {"X-Operator-Token": TOKEN}
    status, _, body = await request(server.port, "POST", "/api/pause", ok)
    assert status == 200 and json.loads(body) == {"paused": True}
    bearer = {"Authorization": f"Bearer {TOKEN}"}
    assert (await request(server.port, "POST", "/api/continue", bearer))[0] == 200
    assert paused.calls == [True, False]


async def test_without_a_token_the_page_is_read_only() -> None:
    called: list[bool] = []
    srv = LiveServer(LiveState({}, 1), LiveConfig(port=0), pause=called.append)
    await srv.start()
    try:
        status, _, body = await request(srv.port, "POST", "/api/pause", {"X-Operator-Token": ""})
        assert status == 403 and b"read-only" in body and called == []
    finally:
        await srv.close()


async def read_event(reader: asyncio.StreamReader) -> dict[str, Any]:
    """The next SSE event's JSON."""
    while True:
        line = await asyncio.wait_for(reader.readline(), 10)
        if line.startswith(b"data: "):
            assert await reader.readline() == b"\n"
            return json.loads(line[6:])


async def test_server_sent_events_push_the_new_samples(server: LiveServer) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    writer.write(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)
    assert head.startswith(b"HTTP/1.1 200") and b"text/event-stream" in head
    first = await read_event(reader)
    assert first["count"] == 3 and len(first["samples"]) == 3 and "info" in first
    server.state.add_sample(row(0.3, x=3.0))
    nxt = await read_event(reader)
    while nxt["count"] == 3:  # pushes before the sample arrived carry none
        assert nxt["samples"] == []
        nxt = await read_event(reader)
    assert "info" not in nxt and nxt["count"] == 4
    assert [s[CHANNELS.index("x")] for s in nxt["samples"]] == [3.0]
    writer.close()


async def test_close_ends_open_streams() -> None:
    srv = LiveServer(LiveState({}, 1), LiveConfig(port=0, rate_hz=50))
    await srv.start()
    reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
    writer.write(b"GET /api/events HTTP/1.1\r\n\r\n")
    await read_event(reader)
    await asyncio.wait_for(srv.close(), 10)
    assert await asyncio.wait_for(reader.read(), 10) is not None  # EOF, not a hang
    writer.close()


async def test_every_url_of_the_page_is_relative_and_works_under_a_prefix(
    server: LiveServer,
) -> None:
    """BlueOS serves the page under a path prefix (and strips it): every URL the page uses
    must resolve under that prefix to a route the server has."""
    html = static_file("index.html").decode()
    js = static_file("live.js").decode()
    urls = re.findall(r'(?:src|href)="([^"]+)"', html)
    urls += re.findall(r'(?:EventSource|fetch)\("([^"]+)"\s*[,)]', js)
    assert 'fetch("api/" + action' in js  # the operator's two POSTs:
    urls += [f"api/{a}" for a in re.findall(r'operator\("(\w+)"\)', js)]
    assert {"live.css", "live.js", "api/events", "api/pause", "api/continue"} <= set(urls)
    base = "http://boat.local/extensionv2/usvcompanion/"
    for url in urls:
        assert not url.startswith("/") and "//" not in url, url
        path = urlsplit(urljoin(base, url)).path
        assert path.startswith("/extensionv2/usvcompanion/")
        stripped = "/" + path.removeprefix("/extensionv2/usvcompanion/")
        method = "POST" if url.startswith("api/p") or url.startswith("api/c") else "GET"
        if url == "api/events":
            continue  # a stream: checked above
        status = (await request(server.port, method, stripped, {"X-Operator-Token": TOKEN}))[0]
        assert status == 200, url


async def test_register_service_is_what_blueos_helper_reads(server: LiveServer) -> None:
    # BlueOS core/services/helper/main.py, ServiceMetadata: these fields are required
    status, _, body = await request(server.port, "GET", "/register_service")
    meta = json.loads(body)
    assert status == 200
    for key in ("name", "description", "icon", "company", "version", "webpage", "api"):
        assert isinstance(meta[key], str), key
    assert meta["icon"].startswith("mdi-") and meta["new_page"] is False
    assert re.fullmatch(r"\d+\.\d+\.\d+.*", meta["version"])


async def test_a_port_in_use_is_a_one_line_error() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        srv = LiveServer(LiveState({}, 1), LiveConfig(port=port))
        with pytest.raises(LiveError) as e:
            await srv.start()
    assert f"port {port}" in str(e.value) and "\n" not in str(e.value)


async def test_serve_with_serves_while_the_run_lasts_and_closes_after() -> None:
    mission = load_mission(CASE_B)
    session = assemble.session(mission)
    view = LiveView(session, mission, clock=lambda: 0.0, cfg=LiveConfig(port=0))
    urls: list[str] = []

    async def run() -> int:
        status, _, body = await request(view.server.port, "GET", "/api/state")
        assert status == 200 and json.loads(body)["info"]["mission"] == mission.name
        return 7

    assert await serve_with(view, run(), urls.append) == 7
    assert urls == [f"http://127.0.0.1:{view.server.port}/"]
    with pytest.raises(OSError):
        await request(view.server.port, "GET", "/")  # closed


async def test_serve_with_a_port_in_use_does_not_start_the_run() -> None:
    mission = load_mission(CASE_B)
    started: list[int] = []

    async def run() -> None:
        started.append(1)

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        cfg = LiveConfig(port=taken.getsockname()[1])
        view = LiveView(assemble.session(mission), mission, lambda: 0.0, cfg=cfg)
        with pytest.raises(LiveError):
            await serve_with(view, run(), print)
    assert started == []
    assert math.isfinite(view.state.info["duration_s"])


# ------------------------------------------------------------------------------- run


def live_mission(tmp_path: Path, **live: Any) -> Path:
    path = tmp_path / "live.yaml"
    path.write_text(yaml.safe_dump(mission_with_live(enabled=True, **live)))
    return path


def test_run_serves_the_page_and_stops_on_sigterm(tmp_path: Path) -> None:
    mission = live_mission(tmp_path, port=0, token=TOKEN)
    cmd = [sys.executable, "-m", "usv_companion", "run", str(mission), "--out",
           str(tmp_path / "out"), "--connect", f"udpin:127.0.0.1:{free_udp_port()}"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert proc.stderr is not None
        url = ""
        for line in proc.stderr:
            m = re.search(r"live page: (http://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url + "api/state", timeout=10) as r:
            snap = json.loads(r.read())
        assert snap["info"]["control"] is True  # a token is configured
        assert snap["engagement"]["status"].startswith("waiting for the autopilot's heartbeat")
        pause = urllib.request.Request(url + "api/pause", method="POST",
                                       headers={"X-Operator-Token": TOKEN})  # fmt: skip
        with urllib.request.urlopen(pause, timeout=10) as r:
            assert json.loads(r.read()) == {"paused": True}
        with urllib.request.urlopen(url + "api/state", timeout=10) as r:
            assert json.loads(r.read())["engagement"]["paused"] is True  # the service's session
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 0


def test_run_with_the_port_in_use_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        mission = live_mission(tmp_path, port=port)
        code = cli.main(["run", str(mission), "--out", str(tmp_path / "out"), "--connect",
                         f"udpin:127.0.0.1:{free_udp_port()}"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("error: live page: cannot listen on 127.0.0.1 port")
    assert "Traceback" not in "\n".join(err)


# ---------------------------------------------------------------------------- BlueOS


def dockerfile_labels() -> tuple[dict[str, str], list[str]]:
    """The LABELs of deploy/blueos/Dockerfile (continuation lines joined) and its CMD."""
    text = (REPO / "deploy" / "blueos" / "Dockerfile").read_text().replace("\\\n", "")
    labels = {}
    for name, single, double in re.findall(r"^LABEL (\w+)=(?:'(.*)'|\"(.*)\")$", text, re.M):
        labels[name] = single or double
    (cmd,) = re.findall(r"^CMD (\[.*\])$", text, re.M)
    return labels, json.loads(cmd)


def test_the_blueos_labels_are_what_blueos_reads() -> None:
    labels, cmd = dockerfile_labels()
    # BlueOS-Extensions-Repository: extension.py reads these labels, models.py ExtensionType
    assert {"version", "permissions", "authors", "company", "type", "tags", "requirements"} <= set(
        labels
    )
    pyproject = (REPO / "pyproject.toml").read_text()
    (version,) = re.findall(r'^version = "(.+)"$', pyproject, re.M)
    assert labels["version"] == version == register_service()["version"]
    assert labels["type"] in {"device-integration", "example", "theme", "other", "tool"}
    assert re.fullmatch(r"core >= \d+\.\d+", labels["requirements"])
    host = json.loads(labels["permissions"])["HostConfig"]
    assert host["NetworkMode"] == "host"
    binds = {b.split(":")[1] for b in host["Binds"]}
    assert binds == {"/missions", "/keys", "/runs"}
    assert all(b.startswith("/usr/blueos/extensions/usv-companion/") for b in host["Binds"])
    for label in ("authors", "company", "tags"):
        json.loads(labels[label])
    assert cmd[:3] == ["usv-companion", "run", "/missions/mission.yaml"]
    assert cmd[cmd.index("--runs") + 1] == "/runs"
