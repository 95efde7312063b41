"""Install the companion service on the boat's Raspberry Pi (Raspberry Pi OS bookworm).

`install [--prefix DIR] [--mission FILE] [--router] [--source DIR] [--dry-run]`, as root. The
steps, each printed as the shell commands it runs (with --dry-run only printed, nothing on
the system is touched; the output is a shell script that does the same):

1. `apt-get install python3-venv` (bookworm's Python is 3.11; PEP 668 reserves the system's
   site-packages for Debian's packages, hence a venv);
2. the system user `usv-companion` (no login, no home directory, group dialout for the UART);
3. a venv in PREFIX/venv (default /opt/usv-companion/venv) and `pip install SOURCE[serial,fast]`
   (a copy of this checkout: the venv does not depend on it afterwards), numba and llvmlite
   from wheels only (they publish aarch64 wheels for CPython 3.11); where there is none it
   says so and installs `SOURCE[serial]`: the backup check then runs as Python, several
   times slower (docs/BENCHMARKS.md); then `SOURCE[uvloop]`, uvloop from a wheel only
   (aarch64 wheels are published), else it says so and the service runs on asyncio's loop;
4. /etc/usv-companion/ (root-owned, readable by the service's group), with FILE copied to
   /etc/usv-companion/mission.yaml unless that file exists, and checked (`usv-companion check`);
5. /var/lib/usv-companion/runs/ (the service's run folders) and /var/lib/usv-companion/numba/
   (the compiled check's cache, `USV_COMPANION_CACHE_DIR` in the unit: compiled at the first
   start, loaded at the next), owned by its user;
6. with --router, deploy/mavlink-router/main.conf to /etc/mavlink-router/main.conf unless that
   file exists (mavlink-router itself is built from its sources, see its README);
7. deploy/usv-companion.service to /etc/systemd/system/ (PREFIX in place of /opt/usv-companion),
   `systemctl daemon-reload`, `systemctl enable usv-companion`.

Running it again upgrades the installed package and the unit and keeps the mission file.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

USER = "usv-companion"
DEFAULT_PREFIX = "/opt/usv-companion"
ETC = "/etc/usv-companion"
STATE = "/var/lib/usv-companion"
#: The compiled check's cache (USV_COMPANION_CACHE_DIR in the unit; usv_companion/jit.py).
CACHE = f"{STATE}/numba"
UNIT_NAME = "usv-companion.service"
UNIT_PATH = f"/etc/systemd/system/{UNIT_NAME}"
ROUTER_CONF = "/etc/mavlink-router/main.conf"


@dataclass(frozen=True)
class Step:
    """One installation step: what it is for, and the shell commands that do it."""

    title: str
    script: str


def source_root() -> Path | None:
    """The checkout this module runs from, if it is one (pyproject.toml and deploy/)."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "deploy" / UNIT_NAME).is_file():
        return root
    return None


def render_unit(template: str, prefix: str) -> str:
    """The unit file for an installation under `prefix` (its venv's path in ExecStart)."""
    return template.replace(f"{DEFAULT_PREFIX}/venv/", f"{prefix.rstrip('/')}/venv/")


def steps(
    source: Path,
    prefix: str = DEFAULT_PREFIX,
    mission: Path | None = None,
    router: bool = False,
    python: str = "python3",
) -> list[Step]:
    """The installation steps (see the module docstring); pure: reads only the unit template."""
    q = shlex.quote
    venv = f"{prefix.rstrip('/')}/venv"
    unit = render_unit((source / "deploy" / UNIT_NAME).read_text(encoding="utf-8"), prefix)
    out = [
        Step("Python's venv module", "apt-get install -y python3-venv"),
        Step(
            f"system user {USER} (no login; group dialout for the autopilot's UART)",
            f"id -u {USER} >/dev/null 2>&1 || useradd --system --user-group --groups dialout "
            f"--home-dir {STATE} --no-create-home --shell /usr/sbin/nologin {USER}",
        ),
        Step(
            f"venv in {venv} with the package, pyserial and numba (the compiled check)",
            f"{q(python)} -m venv {q(venv)}\n"
            f"{q(venv + '/bin/pip')} install --only-binary numba,llvmlite "
            f"{q(str(source) + '[serial,fast]')} || {{\n"
            f"  echo 'install: no numba wheel for this machine: the backup check will run as "
            f"Python (slower)' >&2\n"
            f"  {q(venv + '/bin/pip')} install {q(str(source) + '[serial]')}\n}}",
        ),
        Step(
            "uvloop, the service's event loop (about a fifth of its CPU off; "
            "`service/event_loop.py`)",
            f"{q(venv + '/bin/pip')} install --only-binary uvloop {q(str(source) + '[uvloop]')} "
            f"|| echo 'install: no uvloop wheel for this machine: the service will run on "
            f"the asyncio event loop' >&2",
        ),
    ]
    conf = f"install -d -m 0750 -o root -g {USER} {ETC}"
    if mission is not None:
        conf += (
            f"\ntest -e {ETC}/mission.yaml || "
            f"install -m 0640 -o root -g {USER} {q(str(mission))} {ETC}/mission.yaml"
        )
    conf += (
        f"\ntest ! -e {ETC}/mission.yaml || {q(venv + '/bin/usv-companion')} check "
        f"{ETC}/mission.yaml"
    )
    out.append(Step(f"configuration in {ETC}/ (the mission: {ETC}/mission.yaml)", conf))
    out.append(
        Step(
            f"run folders in {STATE}/runs/, the compiled check's cache in {CACHE}/",
            f"install -d -m 0750 -o {USER} -g {USER} {STATE} {STATE}/runs {CACHE}",
        )
    )
    if router:
        conf_src = source / "deploy" / "mavlink-router" / "main.conf"
        out.append(
            Step(
                f"mavlink-router configuration {ROUTER_CONF}",
                f"test -e {ROUTER_CONF} || install -D -m 0644 {q(str(conf_src))} {ROUTER_CONF}",
            )
        )
    out.append(
        Step(
            f"systemd unit {UNIT_PATH}, enabled at boot",
            f"cat > {UNIT_PATH} <<'UNIT'\n{unit.rstrip()}\nUNIT\n"
            f"chmod 0644 {UNIT_PATH}\n"
            f"systemctl daemon-reload\n"
            f"systemctl enable {UNIT_NAME}",
        )
    )
    return out


def script(all_steps: list[Step]) -> str:
    """The steps as one shell script (what --dry-run prints)."""
    parts = ["#!/bin/sh", "set -e"]
    for i, s in enumerate(all_steps, 1):
        parts += ["", f"# {i}. {s.title}", s.script]
    return "\n".join(parts) + "\n"


NEXT = f"""
Next: put the mission in {ETC}/mission.yaml (its link.connect: /dev/serial0 with link.baud
921600, or udpin:127.0.0.1:14550 behind mavlink-router), then
  sudo systemctl start --no-block {UNIT_NAME}
  systemctl status {UNIT_NAME}        # STATUS: where it stands with the autopilot
  journalctl -u {UNIT_NAME} -f        # the log; run folders in {STATE}/runs/
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--prefix",
        default=DEFAULT_PREFIX,
        metavar="DIR",
        help=f"where the venv goes, DIR/venv (default {DEFAULT_PREFIX})",
    )
    p.add_argument("--mission", metavar="FILE", help=f"mission file to copy to {ETC}/")
    p.add_argument(
        "--router",
        action="store_true",
        help=f"also copy deploy/mavlink-router/main.conf to {ROUTER_CONF}",
    )
    p.add_argument(
        "--source",
        metavar="DIR",
        help="the usv-companion checkout to install (default: the one this command runs from)",
    )
    p.add_argument("--python", default="python3", help="the Python that makes the venv")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print the steps as a shell script and change nothing",
    )


def main(args: argparse.Namespace) -> int:
    source = Path(args.source).resolve() if args.source else source_root()
    if source is None or not (source / "deploy" / UNIT_NAME).is_file():
        print(f"error: no usv-companion checkout with deploy/{UNIT_NAME}: give --source DIR",
              file=sys.stderr)  # fmt: skip
        return 2
    prefix = args.prefix
    if not prefix.startswith("/") or any(c.isspace() for c in prefix):
        print(f"error: --prefix must be an absolute path without blanks, got {prefix!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    mission = Path(args.mission).resolve() if args.mission else None
    if mission is not None and not mission.is_file():
        print(f"error: {mission}: no such file", file=sys.stderr)
        return 2
    todo = steps(source, prefix, mission, args.router, args.python)
    if args.dry_run:
        print(script(todo), end="")
        return 0
    if os.geteuid() != 0:
        print("error: installing needs root: sudo usv-companion install ... "
              "(or --dry-run to see the steps)", file=sys.stderr)  # fmt: skip
        return 2
    for i, s in enumerate(todo, 1):
        print(f"# {i}. {s.title}\n{s.script}", flush=True)
        done = subprocess.run(["sh", "-ec", s.script], check=False)
        if done.returncode != 0:
            print(f"error: step {i} ({s.title}) failed with status {done.returncode}",
                  file=sys.stderr)  # fmt: skip
            return 1
    print(NEXT, end="")
    return 0
