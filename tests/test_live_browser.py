"""The live page in a real browser: `usv-companion demo` serving it, headless Debian Chromium
reading it over the DevTools protocol.

The page must show the run as it flies: the boat's position and the distance it shows are
rows of the run's controller.csv, its sample count and the map's frame count grow, and the
charts' latest values are the page's latest sample. A screenshot is saved in the test's
tmp dir; with USV_LIVE_PNG=PATH it is also copied there (`USV_LIVE_PNG=docs/live.png
python -m pytest tests/test_live_browser.py` refreshes the README's picture).

Skipped when /usr/bin/chromium is absent, but under CI=true (.ci/run installs it), where
that is a failure.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from usv_companion.results.folder import read_controller_csv

websockets = pytest.importorskip("websockets")

CHROMIUM = Path("/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[1]
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--window-size=1400,1000", "--hide-scrollbars",
)  # fmt: skip
#: Trajectory time (s) after which the second reading and the screenshot are taken.
SHOT_T_S = 30.0
#: Generous limits for a loaded 2-core machine (they bound waits, they are not asserted).
START_S, WAIT_S = 60.0, 90.0

pytestmark = pytest.mark.e2e


@pytest.fixture
def chromium() -> Path:
    if not CHROMIUM.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"{CHROMIUM} is missing under CI (.ci/run installs Debian's chromium)")
        pytest.skip(f"{CHROMIUM} is not installed")
    return CHROMIUM


@contextlib.contextmanager
def running(cmd: list[str], **kw: Any) -> Iterator[subprocess.Popen[str]]:
    """A subprocess, terminated (then killed) whatever happens."""
    proc = subprocess.Popen(cmd, text=True, **kw)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def read_url(stream: Any) -> str:
    """The demo's first stderr line: "live page: URL"."""
    line = stream.readline()
    m = re.match(r"live page: (http://\S+)", line)
    assert m, f"no live page URL in the demo's first line: {line!r}"
    return m.group(1)


def devtools_port(profile: Path, proc: subprocess.Popen[str]) -> int:
    """The DevTools port Chromium chose (--remote-debugging-port=0), from its profile."""
    deadline = time.monotonic() + START_S
    f = profile / "DevToolsActivePort"
    while time.monotonic() < deadline:
        if f.exists() and f.read_text().strip():
            return int(f.read_text().split()[0])
        assert proc.poll() is None, "chromium exited"
        time.sleep(0.1)
    raise AssertionError("chromium did not open its DevTools port")


class Page:
    """One page over the DevTools protocol."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self._id = 0

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        await self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == self._id:
                assert "error" not in msg, msg
                return msg["result"]

    async def eval(self, expr: str) -> Any:
        r = await self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        assert "exceptionDetails" not in r, r
        return r["result"].get("value")

    async def until(self, expr: str, what: str) -> Any:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:  # false until the page has loaded, too
            v = await self.eval(f"(() => {{ try {{ return {expr}; }} catch {{ return 0; }} }})()")
            if v:
                return v
            await asyncio.sleep(0.2)
        raise AssertionError(f"the page never showed {what}")


def new_tab(port: int) -> dict[str, Any]:
    """A new blank tab (DevTools HTTP endpoint /json/new, which takes PUT)."""
    req = urllib.request.Request(f"http://127.0.0.1:{port}/json/new", method="PUT")
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


@contextlib.asynccontextmanager
async def page_at(port: int, url: str) -> AsyncIterator[Page]:
    """A new tab, 1400 x 1000 CSS px, navigated to `url`."""
    target = await asyncio.to_thread(new_tab, port)
    async with websockets.connect(target["webSocketDebuggerUrl"], max_size=None) as ws:
        page = Page(ws)
        await page.call("Page.enable")
        await page.call("Emulation.setDeviceMetricsOverride", width=1400, height=1000,
                        deviceScaleFactor=1, mobile=False)  # fmt: skip
        await page.call("Page.navigate", url=url)
        yield page


READ = """(() => { const r = document.getElementById('readout').dataset;
  const m = document.getElementById('map').dataset;
  return {count: +r.count, t: +r.t, x: +r.x, y: +r.y, distance: +r.distance, frames: +m.frames,
    tau_x: JSON.parse(document.getElementById('c-tau_x').dataset.last || 'null'),
    dist_chart: JSON.parse(document.getElementById('c-distance').dataset.last || 'null'),
    phase: document.getElementById('phase').textContent,
    targets: S.targets.map((t) => t.name + ':' + t.kind),
    filter_seen: S.rows.some((row) => row[S.cols.filter_active] === 1),
    notices: document.getElementById('notices').children.length}; })()"""


async def watch(port: int, url: str, shot: Path) -> list[dict[str, Any]]:
    """Two readings of the page some samples apart, and a screenshot after the second."""
    async with page_at(port, url) as page:
        await page.until("+document.getElementById('readout').dataset.count > 100", "samples")
        first = await page.eval(READ)
        # case B: the filter acts from about 20 s to 31 s of the trajectory
        await page.until(f"+document.getElementById('readout').dataset.t > {SHOT_T_S}", "t > 30 s")
        second = await page.eval(READ)
        png = await page.call("Page.captureScreenshot", format="png")
        shot.write_bytes(base64.b64decode(png["data"]))
    return [first, second]


def test_live_page_shows_the_run_in_chromium(chromium: Path, tmp_path: Path) -> None:
    out, profile = tmp_path / "run", tmp_path / "profile"
    # speedup 1: on a loaded machine the SITL and the service keep up with real time (at 2
    # they fell seconds behind, a vehicle state timeout at load 8 on 2 cores)
    demo = [sys.executable, "-m", "usv_companion", "demo", "--no-plots", "--speedup", "1",
            "--out", str(out), "--live-port", "0"]  # fmt: skip
    browser = [str(chromium), *FLAGS, f"--user-data-dir={profile}",
               "--remote-debugging-port=0", "about:blank"]  # fmt: skip
    # the browser first: its start-up (slow on a loaded machine) is not raced with the flight
    with running(browser, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as chrome:
        port = devtools_port(profile, chrome)
        with running(demo, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, cwd=REPO) as proc:
            assert proc.stderr is not None
            url = read_url(proc.stderr)
            try:
                readings = asyncio.run(watch(port, url, tmp_path / "live.png"))
            except AssertionError as e:  # say what the demo was doing
                alive = proc.poll() is None
                if alive:
                    proc.terminate()
                tail = proc.stderr.read()[-2000:]
                state = "was still running" if alive else f"had exited {proc.returncode}"
                raise AssertionError(f"{e}; the demo {state}: {tail}") from None
            tail = proc.stderr.read()[-2000:]  # the status line, until the demo ends
            assert proc.wait(WAIT_S) == 0, tail
    first, second = readings
    assert second["count"] > first["count"] + 100
    assert second["frames"] > first["frames"]
    assert second["filter_seen"]  # the switching chart has had the filter on
    assert second["targets"] == ["vessel:interest"]  # case B's target, reported by AIS
    assert first["phase"].startswith("engaged") and second["notices"] >= 1
    ctrl, _ = read_controller_csv(out / "service" / "controller.csv")
    for r in readings:  # the page's sample is a row of the run's controller.csv
        i = int(np.argmin(np.abs(ctrl["t"] - r["t"])))
        assert abs(ctrl["t"][i] - r["t"]) < 1e-3
        assert abs(ctrl["x"][i] - r["x"]) < 1e-3 and abs(ctrl["y"][i] - r["y"]) < 1e-3
        assert abs(ctrl["nearest_distance"][i] - r["distance"]) < 1e-3
        assert r["tau_x"][0] == pytest.approx(ctrl["tau_x"][i], abs=0.5)
        assert r["dist_chart"][0] == pytest.approx(r["distance"], abs=1e-9)
    assert second["t"] > first["t"]
    png = (tmp_path / "live.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    target = os.environ.get("USV_LIVE_PNG")
    if target:
        shutil.copyfile(tmp_path / "live.png", target)
