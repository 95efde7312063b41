"""Start and stop ArduPilot's Rover firmware built for its SITL board (`ardurover`).

The firmware writes `eeprom.bin`, `logs/` and `terrain/` where it starts, so it always runs
in a working directory of its own. `-w` wipes the stored parameters (a factory-fresh board)
and `--defaults` loads parameter files over the firmware's defaults. Instance N moves every
port by 10·N (`-I N`): the JSON physics port 9002, the TCP serial ports 5760 + 10·N + n.
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..launch import die_with_parent

#: Where the tests and the README look for the firmware when USV_ARDUPILOT_FIRMWARE is unset:
#: `../shared/ardupilot/ardurover` from the repository root.
REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FIRMWARE = REPO_ROOT.parent / "shared" / "ardupilot" / "ardurover"
#: The accelerometer calibration a bench-calibrated board has, and FRAME_CLASS 2 (boat).
BENCH_PARAMS = REPO_ROOT / "config" / "ardupilot" / "sitl-bench.param"
#: The firmware's JSON physics port for instance 0 (`libraries/SITL/SIM_JSON.cpp`).
JSON_PORT = 9002


def find_firmware(path: str | Path | None = None) -> Path | None:
    """The firmware named, else $USV_ARDUPILOT_FIRMWARE, else DEFAULT_FIRMWARE; None if that
    file is not an executable."""
    chosen = Path(path or os.environ.get("USV_ARDUPILOT_FIRMWARE") or DEFAULT_FIRMWARE)
    return chosen if chosen.is_file() and os.access(chosen, os.X_OK) else None


@dataclass
class FirmwareArgs:
    """The command line of one firmware instance."""

    firmware: Path
    model: str = "JSON:127.0.0.1"
    home: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # lat, lon (deg), alt, hdg
    defaults: Sequence[Path] = ()
    serials: dict[int, str] = field(default_factory=dict)  # n -> "udpclient:HOST:PORT", ...
    speedup: float = 1.0
    instance: int = 0
    wipe: bool = True

    def argv(self) -> list[str]:
        lat, lon, alt, hdg = self.home
        # absolute paths: the firmware runs in a working directory of its own
        firmware = Path(self.firmware).resolve()
        argv = [str(firmware), "-M", self.model, "-O", f"{lat:.9f},{lon:.9f},{alt:g},{hdg:g}"]
        if self.wipe:
            argv.append("-w")
        if self.defaults:
            argv += ["--defaults", ",".join(str(Path(p).resolve()) for p in self.defaults)]
        for n, spec in sorted(self.serials.items()):
            argv += [f"--serial{n}", spec]
        argv += ["--speedup", f"{self.speedup:g}", "-I", str(self.instance)]
        return argv

    @property
    def json_port(self) -> int:
        return JSON_PORT + 10 * self.instance


class FirmwareProcess:
    """One running firmware, in `workdir`, its console in `workdir/firmware.log`."""

    def __init__(self, args: FirmwareArgs, workdir: str | Path) -> None:
        self.args = args
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = self.workdir / "firmware.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        # killed with its parent: a firmware waiting on its JSON physics ignores SIGTERM
        orphan = functools.partial(die_with_parent, signal.SIGKILL)
        self.proc = subprocess.Popen(
            args.argv(),
            cwd=self.workdir,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=orphan if sys.platform.startswith("linux") else None,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def console(self) -> str:
        """What the firmware printed so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, grace_s: float = 2.0) -> int | None:
        """SIGTERM, then SIGKILL after `grace_s`: a firmware waiting on its JSON physics may
        ignore SIGTERM. Returns its exit code."""
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def __enter__(self) -> FirmwareProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
