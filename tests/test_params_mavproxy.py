"""The service's parameters from MAVProxy, over 127.0.0.1 through a router.

SITL (the stock Rover with rc_skid.param), the service and MAVProxy as the ground station,
each on its own UDP endpoint of a router that forwards every datagram to every other
endpoint, as mavlink-router does. MAVProxy runs as a child process addressed to component
191 (`--target-system 1 --target-component 191`, as `vehicle 1:191` does at its prompt)
and is driven through its standard input: `param fetch`, `param show`, `param set` and its
retries, exactly as an operator types them. Its parameter download by MAVFTP is off (the
service has no MAVFTP): it lists with PARAM_REQUEST_LIST. The service persists what the
session hands it (`ParamsChanged`) in its `params_path`, as `run` does, and a second
service started on the same port reads the file back.

Every process started here is stopped here; assertions are on MAVProxy's output, the
session and the file; the timeouts are generous and nothing asserts a wall-clock time.
"""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from sitl.launch import shipped_params, start_sitl, stop_sitl
from usv_companion import assemble
from usv_companion.harness.pilot import free_udp_port, until_bound
from usv_companion.service import param_store
from usv_companion.service.companion import Service
from usv_companion.settings.mission import load_mission

pytest.importorskip("MAVProxy")
pytestmark = pytest.mark.e2e
#: MAVProxy's script, installed beside this interpreter (the dev extra) or on the PATH.
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
if not MAVPROXY.exists():
    MAVPROXY = Path(shutil.which("mavproxy.py") or MAVPROXY)
TIMEOUT_S = 60.0
NAMES = [
    "USV_ENGAGE", "USV_RMIN_MARGIN", "USV_TGT_MMSI_HI", "USV_TGT_MMSI_LO", "USV_STANDOFF",
    "USV_SPEED_MAX", "USV_FS_TGT_LOST", "USV_FS_GCS_LOST", "USV_TELEM_HZ",
]  # fmt: skip


def mission_file(tmp: Path) -> Path:
    data = {
        "name": "params",
        "origin": {"lat_deg": 50.36, "lon_deg": -4.14},
        "vehicle": {"thruster_max_n": 4500.0},
        "trajectory": {"type": "line", "start_m": [-25.0, -25.0], "velocity_mps": [1.0, 1.0]},
        "targets": [
            {"name": "ship", "r_min_m": 5.0, "position_m": [0.5, -0.5], "mmsi": 235000001}
        ],
        "sim": {"rate_hz": 20.0, "duration_s": 600.0},
    }
    path = tmp / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@dataclass
class Router(asyncio.DatagramProtocol):
    """One UDP socket; each datagram goes to every other endpoint: the service and the ground
    station at known ports, the SITL wherever it writes from."""

    service: tuple[str, int]
    gcs: tuple[str, int]
    sitl: Any = None
    udp: Any = None
    counts: dict[str, int] = field(default_factory=lambda: {"sitl": 0, "service": 0, "gcs": 0})

    def datagram_received(self, data: bytes, addr: Any) -> None:
        addr = tuple(addr[:2])
        if addr == self.service:
            who = "service"
        elif addr == self.gcs:
            who = "gcs"
        else:
            who, self.sitl = "sitl", addr
        self.counts[who] += 1
        for name, to in (("sitl", self.sitl), ("service", self.service), ("gcs", self.gcs)):
            if name != who and to is not None:
                self.udp.sendto(data, to)


class MavProxy:
    """MAVProxy as a child process; commands to its stdin, its output collected."""

    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.out = ""
        self.reader = asyncio.create_task(self._read())

    @classmethod
    async def start(cls, gcs_port: int, cwd: Path, sysid: int = 255) -> MavProxy:
        """MAVProxy listening on udp GCS_PORT as ground station `sysid`, talking to the
        service (component 191), its param module only, no streams asked for."""
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{gcs_port}",
            "--target-system=1", "--target-component=191", f"--source-system={sysid}",
            "--default-modules=param", "--no-state", "--streamrate=-1",
            "--cmd=set param_ftp 0",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=cwd,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        return cls(proc)

    async def _read(self) -> None:
        assert self.proc.stdout is not None
        while chunk := await self.proc.stdout.read(4096):
            self.out += chunk.decode(errors="replace")

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())

    async def expect(self, pattern: str, start: int = 0, timeout: float = TIMEOUT_S) -> re.Match:
        """The first match of `pattern` in the output from `start` on, once it appears."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while (m := re.compile(pattern, re.M).search(self.out, start)) is None:
            if loop.time() > deadline or self.proc.returncode is not None:
                raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n{self.out}")
            await asyncio.sleep(0.05)
        return m

    async def stop(self) -> None:
        """End of input: MAVProxy exits; killed if it has not after a while."""
        if self.proc.returncode is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                await asyncio.wait_for(self.proc.wait(), 15.0)
            except asyncio.TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        await self.reader


async def until(cond: Any) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + TIMEOUT_S
    while not cond():
        assert loop.time() < deadline, "condition not reached"
        await asyncio.sleep(0.05)


@dataclass
class Rig:
    """The router, MAVProxy, the parameter file and the running service."""

    mission: Path
    router: Router
    mavproxy: MavProxy
    port: int
    running: list[tuple[Service, asyncio.Event, asyncio.Task[int]]] = field(default_factory=list)

    @property
    def store(self) -> Path:
        return param_store.path_for(self.mission)

    @property
    def service(self) -> Service:
        return self.running[-1][0]

    async def start_service(self) -> Service:
        """A service on the rig's port, its session built with the parameter file's values."""
        mission = load_mission(self.mission)
        session = assemble.session(mission, params=param_store.load(self.store))
        out = self.mission.parent / f"svc{len(self.running) + 1}"
        service = Service(session, f"udpin:127.0.0.1:{self.port}", out, params_path=self.store)
        stop = asyncio.Event()
        task = asyncio.create_task(service.run(stop))
        self.running.append((service, stop, task))
        await until_bound(service, task)
        return service

    async def stop_service(self) -> None:
        _, stop, task = self.running.pop()
        stop.set()
        await task


@asynccontextmanager
async def rig(tmp_path: Path) -> AsyncIterator[Rig]:
    """Router, service, MAVProxy, SITL: all on 127.0.0.1; everything stopped on the way out."""
    mission_path = mission_file(tmp_path)
    router_port, service_port, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
    loop = asyncio.get_running_loop()
    router = Router(("127.0.0.1", service_port), ("127.0.0.1", gcs_port))
    router.udp, _ = await loop.create_datagram_endpoint(
        lambda: router, local_addr=("127.0.0.1", router_port)
    )
    r: Rig | None = None
    sitl = None
    try:
        r = Rig(mission_path, router, await MavProxy.start(gcs_port, tmp_path), service_port)
        await r.start_service()
        await r.mavproxy.expect(r"Waiting for heartbeat")  # its port is bound
        # every local port is bound before the SITL takes ephemeral ones
        sitl = start_sitl(
            mission_path,
            outs=[f"udpout:127.0.0.1:{router_port}"],
            params_files=[shipped_params("rc_skid")],
            stdout=asyncio.subprocess.DEVNULL,
        )
        await until(lambda: r is not None and r.service.session.sysid == 1)
        yield r
    finally:
        if r is not None:
            await r.mavproxy.stop()
            while r.running:
                await r.stop_service()
        if sitl is not None:
            stop_sitl(sitl)
            assert sitl.poll() is not None
        router.udp.close()


def shown(out: str, name: str) -> float:
    """The value `param show` printed last for `name`."""
    found = re.findall(rf"^(?:MAV> )*{name}\s+(\S+)\s*$", out, re.M)
    assert found, f"{name} not shown in:\n{out}"
    return float(found[-1])


async def test_mavproxy_lists_and_sets_the_component_191_parameters(tmp_path: Path) -> None:
    async with rig(tmp_path) as r:
        mp = r.mavproxy
        # MAVProxy's own download (PARAM_REQUEST_LIST to 1:191) finds the whole table
        await mp.expect(rf"Received {len(NAMES)} parameters")
        mark = len(mp.out)
        mp.send("param show USV*")
        await mp.expect(r"USV_TELEM_HZ\s+\S+", mark)
        listing = mp.out[mark:]
        assert {n: shown(listing, n) for n in NAMES} == {
            "USV_ENGAGE": 1.0, "USV_RMIN_MARGIN": 0.0, "USV_TGT_MMSI_HI": 235.0,
            "USV_TGT_MMSI_LO": 1.0, "USV_STANDOFF": 5.0, "USV_SPEED_MAX": 5.0,
            "USV_FS_TGT_LOST": 0.0, "USV_FS_GCS_LOST": 0.0, "USV_TELEM_HZ": 4.0,
        }  # fmt: skip
        mark = len(mp.out)
        mp.send("param show *")  # the autopilot's table is not mixed into component 191's
        await mp.expect(r"USV_TELEM_HZ\s+\S+", mark)
        assert "SERVO1_FUNCTION" not in mp.out[mark:]

        mark = len(mp.out)
        mp.send("param set USV_TELEM_HZ 2")
        mp.send("param set USV_STANDOFF 8")
        mp.send("param set USV_FS_GCS_LOST 1")
        await mp.expect(r"AP: USV_FS_GCS_LOST set to 1", mark)
        session = r.service.session
        await until(lambda: session.settings.gcs_lost == "release")
        assert session.settings.telemetry_rate_hz == 2.0
        assert session.targets.interests[0].r_min_m == 8.0
        mark = len(mp.out)
        mp.send("param fetch USV_TELEM_HZ")  # a read by name, printed when answered
        await mp.expect(r"USV_TELEM_HZ = 2\.0+\b", mark)

        # out of range: refused; MAVProxy is told why, and gives up after its retries
        mark = len(mp.out)
        mp.send("param set USV_TELEM_HZ 99")
        await mp.expect(r"AP: USV_TELEM_HZ 99 outside 0\.\.50 Hz", mark)
        await mp.expect(r"Failed to set USV_TELEM_HZ to 99 \(invalid returned value 2", mark)
        assert session.settings.telemetry_rate_hz == 2.0

        # persisted beside the mission; a restarted service serves the file's values
        assert param_store.load(r.store) == {
            "USV_STANDOFF": 8.0, "USV_FS_GCS_LOST": 1.0, "USV_TELEM_HZ": 2.0
        }  # fmt: skip
        await r.stop_service()
        again = await r.start_service()
        await until(lambda: again.session.sysid == 1)
        assert again.session.settings.telemetry_rate_hz == 2.0
        mark = len(mp.out)
        mp.send("param fetch USV_STANDOFF")
        await mp.expect(r"USV_STANDOFF = 8\.0+\b", mark)
        assert min(r.router.counts.values()) > 0
