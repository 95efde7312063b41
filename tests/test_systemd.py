"""Running under systemd: the sd_notify client, the service's READY / STATUS / WATCHDOG /
STOPPING (a fake `$NOTIFY_SOCKET`: a Unix datagram socket bound in a temporary folder), the
unit file, the mavlink-router configuration and `install --dry-run`.

The watchdog tests stall the control loop on purpose from its `on_tick` hook and put marker
datagrams into the same socket from the same thread as the service's notifications, so the
order in which the listener receives them is the order in which they were sent: "no
WATCHDOG=1 while the loop was starved" is checked by that order, not by any clock.
"""

from __future__ import annotations

import asyncio
import configparser
import shlex
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from test_service_e2e import mission_file, rig

from usv_companion import assemble, cli
from usv_companion.commands import install
from usv_companion.service.companion import Service, engagement_status
from usv_companion.service.systemd import Notifier
from usv_companion.settings.mission import load_mission

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "deploy" / "usv-companion.service"
ROUTER = REPO / "deploy" / "mavlink-router" / "main.conf"
BEGIN, END = "X-TEST=stall-begin", "X-TEST=stall-end"


class Listener:
    """The service manager's end of `$NOTIFY_SOCKET`: a thread that records every datagram."""

    def __init__(self, address: str) -> None:
        self.address = address
        bind = "\0" + address[1:] if address.startswith("@") else address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.settimeout(0.05)
        self.datagrams: list[list[str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams.append(data.decode().split("\n"))

    def lines(self) -> list[str]:
        return [line for d in list(self.datagrams) for line in d]

    def index(self, line: str) -> int:
        """Position of the first datagram holding `line` (-1: none yet)."""
        return next((i for i, d in enumerate(list(self.datagrams)) if line in d), -1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()


@pytest.fixture
def listener() -> Iterator[Listener]:
    # a short folder: a socket path has at most 107 bytes, and pytest's tmp_path can be longer
    folder = tempfile.mkdtemp(prefix="sdn-")
    lst = Listener(f"{folder}/notify")
    try:
        yield lst
    finally:
        lst.close()
        shutil.rmtree(folder)


class Stall:
    """An `on_tick` hook that starves the control loop: on each of its ticks it blocks the
    event loop for the next of `sleeps_s`, bracketed by BEGIN (before the first sleep) and
    END (on the tick after the last one, whose keep-alive check comes before it)."""

    def __init__(self, address: str, sleeps_s: list[float]) -> None:
        self.sleeps_s = list(sleeps_s)
        self.started = self.done = False
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)  # blocking: never dropped
        self.address = address

    def __call__(self, session: Any, now: float) -> None:
        if self.done:
            return
        if not self.started:
            self.started = True
            self.sock.sendto(BEGIN.encode(), self.address)
        if self.sleeps_s:
            time.sleep(self.sleeps_s.pop(0))  # blocks the event loop, as a hung step would
            return
        self.sock.sendto(END.encode(), self.address)
        self.done = True
        self.sock.close()


async def until(cond: Callable[[], bool], timeout_s: float = 60.0) -> None:
    """Wait for `cond` (generously: a loaded two-core machine is slow, never this slow)."""
    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.02)


def pinged_after(lst: Listener, marker: str) -> bool:
    """A WATCHDOG=1 has arrived after `marker`."""
    i = lst.index(marker)
    return i >= 0 and any("WATCHDOG=1" in d for d in lst.datagrams[i + 1 :])


def assert_no_watchdog_while_starved(lst: Listener) -> None:
    begin, end = lst.index(BEGIN), lst.index(END)
    assert 0 < begin < end
    assert any("WATCHDOG=1" in d for d in lst.datagrams[:begin])  # alive before
    inside = [d for d in lst.datagrams[begin + 1 : end] if "WATCHDOG=1" in d]
    assert inside == []
    assert pinged_after(lst, END)  # and alive again after


# ------------------------------------------------------------------ Notifier


def test_without_notify_socket_the_notifier_does_nothing() -> None:
    n = Notifier.from_environment({})
    assert not n.enabled and n.watchdog_interval_s is None
    assert not n.ready() and not n.watchdog() and not n.status("x") and not n.stopping()
    assert n._sock is None and n.sent == 0 and n.failed == 0


@pytest.mark.parametrize(
    ("env", "enabled", "interval"),
    [
        ({"NOTIFY_SOCKET": "/run/systemd/notify"}, True, None),
        ({"NOTIFY_SOCKET": "@abstract"}, True, None),
        ({"NOTIFY_SOCKET": "relative/path"}, False, None),
        ({"NOTIFY_SOCKET": "vsock:2:1234"}, False, None),
        ({"NOTIFY_SOCKET": "/n", "WATCHDOG_USEC": "5000000"}, True, 2.5),
        ({"NOTIFY_SOCKET": "/n", "WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "4242"}, True, 2.5),
        ({"NOTIFY_SOCKET": "/n", "WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "1"}, True, None),
        ({"NOTIFY_SOCKET": "/n", "WATCHDOG_USEC": "five"}, True, None),
        ({"NOTIFY_SOCKET": "/n", "WATCHDOG_USEC": "0"}, True, None),
        ({"WATCHDOG_USEC": "5000000"}, False, None),
    ],
)
def test_the_environment_decides_socket_and_watchdog(
    env: dict[str, str], enabled: bool, interval: float | None
) -> None:
    n = Notifier.from_environment(env, pid=4242)
    assert n.enabled is enabled
    assert n.watchdog_interval_s == interval


def test_notifications_reach_a_path_socket(listener: Listener) -> None:
    n = Notifier(listener.address, 1_000_000)
    assert n.ready() and n.watchdog() and n.status("idle: two\nlines") and n.stopping()
    assert n.notify("WATCHDOG=1", "EXTEND_TIMEOUT_USEC=1000000")
    n.close()
    deadline = time.monotonic() + 10
    while len(listener.datagrams) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert listener.datagrams == [
        ["READY=1"], ["WATCHDOG=1"], ["STATUS=idle: two lines"], ["STOPPING=1"],
        ["WATCHDOG=1", "EXTEND_TIMEOUT_USEC=1000000"],
    ]  # fmt: skip


def test_notifications_reach_an_abstract_socket() -> None:
    lst = Listener(f"@usv-companion-test-{time.monotonic_ns()}")
    try:
        n = Notifier(lst.address)
        assert n.ready()
        deadline = time.monotonic() + 10
        while not lst.datagrams and time.monotonic() < deadline:
            time.sleep(0.01)
        assert lst.datagrams == [["READY=1"]]
    finally:
        lst.close()


def test_a_missing_socket_is_reported_once_and_never_raises(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    n = Notifier(str(tmp_path / "nobody"))
    assert not n.ready() and not n.watchdog()
    assert n.failed == 2
    assert len([r for r in caplog.records if "sd_notify" in r.getMessage()]) == 1


def test_a_full_socket_queue_never_blocks_the_sender() -> None:
    folder = tempfile.mkdtemp(prefix="sdn-")
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as deaf:
            deaf.bind(f"{folder}/notify")  # bound, never read
            n = Notifier(f"{folder}/notify")
            results = [n.watchdog() for _ in range(2000)]
            n.close()
        assert results[0] and not results[-1]  # the queue filled up; no call blocked
    finally:
        shutil.rmtree(folder)


# ------------------------------------------------------- the service's notifications


def _stub(**over: Any) -> Any:
    base = {"sysid": 1, "link": SimpleNamespace(link_ok=True),
            "preflight": SimpleNamespace(state="passed", failure=""), "phase": "idle",
            "fault": "", "waiting": "", "mode_name": "MANUAL"}  # fmt: skip
    return SimpleNamespace(**{**base, **over})


@pytest.mark.parametrize(
    ("over", "text"),
    [
        ({"sysid": None}, "waiting for the autopilot's heartbeat on udpin:0.0.0.0:14550"),
        ({"link": SimpleNamespace(link_ok=False)}, "autopilot heartbeat lost"),
        ({"preflight": SimpleNamespace(state="running", failure="")},
         "preflight: reading parameters"),
        ({"preflight": SimpleNamespace(state="failed",
                                       failure="preflight: PILOT_STEER_TYPE is 0, needs 1")},
         "preflight: PILOT_STEER_TYPE is 0, needs 1"),
        ({}, "idle: ready; engages when armed in MANUAL"),
        ({"waiting": "no fresh vehicle state"}, "idle: no fresh vehicle state"),
        ({"phase": "engaged"}, "engaged in MANUAL"),
        ({"phase": "faulted", "fault": "neutral"},
         "faulted (neutral): until the pilot disarms or changes mode"),
    ],
)  # fmt: skip
def test_the_status_line_says_where_the_service_stands(over: dict[str, Any], text: str) -> None:
    assert engagement_status(_stub(**over), "udpin:0.0.0.0:14550") == text


async def test_the_control_loop_stops_its_keepalives_while_starved(
    tmp_path: Path, listener: Listener
) -> None:
    """No autopilot: the loop pings WATCHDOG=1 with EXTEND_TIMEOUT_USEC (not ready yet) and
    the status says it waits; starved, it sends none; then it pings again."""
    session = assemble.session(load_mission(mission_file(tmp_path)))
    svc = Service(session, "udpin:127.0.0.1:9", None, 5.0,
                  notifier=Notifier(listener.address, 100_000))  # fmt: skip
    stop = asyncio.Event()
    loop = asyncio.create_task(svc._control_loop(stop))
    try:
        await until(lambda: "WATCHDOG=1" in listener.lines())
        assert "EXTEND_TIMEOUT_USEC=100000" in listener.lines()
        assert "STATUS=waiting for the autopilot's heartbeat on udpin:127.0.0.1:9" in (
            listener.lines()
        )
        # 20 ms of wall time per period at 20 Hz and x5: every sleep is > 2 periods late
        stall = Stall(listener.address, [0.06] * 10 + [0.4])
        svc.on_tick = stall
        await until(lambda: stall.done)
        await until(lambda: pinged_after(listener, END))
    finally:
        stop.set()
        await loop
    assert_no_watchdog_while_starved(listener)
    assert svc.late_ticks >= 11
    assert "READY=1" not in listener.lines()


async def test_without_a_watchdog_the_loop_only_extends_the_start_timeout(
    tmp_path: Path, listener: Listener
) -> None:
    session = assemble.session(load_mission(mission_file(tmp_path)))
    svc = Service(session, "udpin:127.0.0.1:9", None, 5.0, notifier=Notifier(listener.address))
    stop = asyncio.Event()
    loop = asyncio.create_task(svc._control_loop(stop))
    try:
        await until(lambda: any(f.startswith("STATUS=") for f in listener.lines()))
        await until(lambda: "EXTEND_TIMEOUT_USEC=15000000" in listener.lines())
    finally:
        stop.set()
        await loop
    assert "WATCHDOG=1" not in listener.lines()


@pytest.mark.e2e
async def test_under_systemd_ready_watchdog_and_none_while_the_loop_is_starved(
    tmp_path: Path, listener: Listener, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The service against the SITL with `$NOTIFY_SOCKET` set: READY=1 once the preflight
    has passed, WATCHDOG=1 from the loop, none while the loop is starved (and hung), pings
    again afterwards, STOPPING=1 at the end."""
    monkeypatch.setenv("NOTIFY_SOCKET", listener.address)
    monkeypatch.setenv("WATCHDOG_USEC", "200000")  # a keep-alive every 0.1 s of wall time
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    async with rig(tmp_path, mission_file(tmp_path)) as r:
        assert r.service.notifier.enabled
        await until(lambda: listener.index("READY=1") >= 0)
        ready = listener.index("READY=1")
        await until(lambda: any("WATCHDOG=1" in d for d in listener.datagrams[ready + 1 :]))
        stall = Stall(listener.address, [0.06] * 20 + [0.5])
        r.service.on_tick = stall
        await until(lambda: stall.done)
        r.service.on_tick = None
        await until(lambda: pinged_after(listener, END))
    await until(lambda: "STOPPING=1" in listener.lines(), 10.0)
    assert_no_watchdog_while_starved(listener)
    lines = listener.lines()
    assert lines.count("READY=1") == 1
    statuses = [line for line in lines if line.startswith("STATUS=")]
    assert statuses[0].startswith("STATUS=waiting for the autopilot's heartbeat on udpin:")
    assert statuses[-1].startswith("STATUS=stopping")
    # the start timeout is extended only before READY
    extend = [i for i, d in enumerate(listener.datagrams) if any(
        f.startswith("EXTEND_TIMEOUT_USEC=") for f in d)]  # fmt: skip
    assert extend and max(extend) < ready


# ------------------------------------------------------------------ deployment


def _ini(path: Path) -> configparser.ConfigParser:
    ini = configparser.ConfigParser(interpolation=None, strict=True)
    ini.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    ini.read_string(path.read_text(encoding="utf-8"), str(path))
    return ini


def test_the_unit_file_is_a_notify_service_with_a_watchdog() -> None:
    unit = _ini(UNIT)
    svc = unit["Service"]
    assert svc["Type"] == "notify" and svc["NotifyAccess"] == "main"
    assert float(svc["WatchdogSec"]) > 0
    assert svc["Restart"] == "on-failure" and float(svc["RestartSec"]) > 0
    assert svc["User"] == "usv-companion" and svc["SupplementaryGroups"] == "dialout"
    assert svc["WorkingDirectory"] == "/var/lib/usv-companion"
    assert svc["ProtectSystem"] == "strict"
    assert "/var/lib/usv-companion" in svc["ReadWritePaths"].split()
    env = dict(kv.split("=", 1) for kv in shlex.split(svc["Environment"]))
    cache = env["USV_COMPANION_CACHE_DIR"]  # the compiled check's cache, writable by the unit
    assert cache == install.CACHE and cache.startswith(svc["ReadWritePaths"] + "/")
    for hides_the_uart in ("PrivateDevices", "DevicePolicy", "DeviceAllow", "ProtectClock"):
        assert hides_the_uart not in svc
    assert unit["Install"]["WantedBy"] == "multi-user.target"
    argv = shlex.split(svc["ExecStart"])
    assert argv[:3] == ["/opt/usv-companion/venv/bin/usv-companion", "run",
                        "/etc/usv-companion/mission.yaml"]  # fmt: skip
    args = cli.build_parser().parse_args(argv[1:])  # the command line is one `run` takes
    assert args.command == "run" and args.runs == "/var/lib/usv-companion/runs"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    text = UNIT.read_text().replace("/opt/usv-companion/venv/bin/usv-companion", "/bin/true")
    (tmp_path / "usv-companion.service").write_text(text)
    done = subprocess.run(["systemd-analyze", "verify", str(tmp_path / "usv-companion.service")],
                          capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "usv-companion.service" not in done.stderr, done.stderr  # no unknown key, no error


def test_the_router_configuration_has_the_three_endpoints() -> None:
    conf = _ini(ROUTER)
    uart = conf["UartEndpoint autopilot"]
    assert uart["Device"] == "/dev/serial0" and uart["Baud"] == "921600"
    companion = conf["UdpEndpoint companion"]
    assert (companion["Mode"], companion["Address"], companion["Port"]) == (
        "Normal", "127.0.0.1", "14550",
    )  # fmt: skip
    assert conf["UdpEndpoint gcs"]["Mode"] in ("Normal", "Server")
    assert "General" in conf
    for section in conf.sections():
        for key, value in conf[section].items():
            assert "#" not in value, f"[{section}] {key}: comments go on their own line"


def test_install_dry_run_prints_the_steps_and_touches_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def forbidden(*a: Any, **k: Any) -> Any:
        raise AssertionError(f"--dry-run ran {a}")

    monkeypatch.setattr(subprocess, "run", forbidden)
    monkeypatch.setattr(install.subprocess, "run", forbidden)
    prefix = tmp_path / "opt" / "usv"
    existed = {p: Path(p).exists() for p in (install.UNIT_PATH, install.ETC, install.STATE)}
    mission = REPO / "config" / "case_b.yaml"
    code = cli.main(["install", "--dry-run", "--prefix", str(prefix), "--mission", str(mission),
                     "--router"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert not prefix.exists() and not (tmp_path / "opt").exists()
    assert {p: Path(p).exists() for p in existed} == existed
    for expected in (
        "apt-get install -y python3-venv",
        "useradd --system --user-group --groups dialout",
        f"python3 -m venv {prefix}/venv",
        f"{prefix}/venv/bin/pip install --only-binary numba,llvmlite '{REPO}[serial,fast]' || {{",
        "install: no numba wheel for this machine: the backup check will run as Python",
        f"  {prefix}/venv/bin/pip install '{REPO}[serial]'\n}}",
        f"{prefix}/venv/bin/pip install --only-binary uvloop '{REPO}[uvloop]' || echo",
        "install: no uvloop wheel for this machine: the service will run on the asyncio event "
        "loop' >&2",
        f"install -m 0640 -o root -g usv-companion {mission} /etc/usv-companion/mission.yaml",
        "install -d -m 0750 -o usv-companion -g usv-companion /var/lib/usv-companion "
        "/var/lib/usv-companion/runs /var/lib/usv-companion/numba",
        "/etc/mavlink-router/main.conf",
        "cat > /etc/systemd/system/usv-companion.service <<'UNIT'",
        f"ExecStart={prefix}/venv/bin/usv-companion run /etc/usv-companion/mission.yaml",
        "systemctl daemon-reload",
        "systemctl enable usv-companion.service",
    ):
        assert expected in out, expected
    monkeypatch.undo()
    if shutil.which("sh"):
        syntax = subprocess.run(["sh", "-n"], input=out, text=True, capture_output=True,
                                check=False)  # fmt: skip
        assert syntax.returncode == 0, syntax.stderr  # a shell script, only parsed here


def test_install_refuses_a_relative_prefix(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["install", "--dry-run", "--prefix", "opt/usv"]) == 2
    assert "--prefix must be an absolute path" in capsys.readouterr().err
