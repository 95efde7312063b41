"""The controller step and the service loop on a Raspberry Pi 4 core, emulated.

Method: the benchmark process (the service and the controller) runs in a cgroup (v1 `cpu`
controller) whose CFS quota is `PI_CORE_FRACTION` of one core (`cpu.cfs_period_us` 4000:
1 ms of CPU in every 4 ms), so it has the throughput of a core that much slower; the SITL
child is moved back out of the cgroup, so only the companion is slowed. The fraction is
not measured on a Pi here: a Pi 4's Cortex-A72 at 1.5 GHz scores about 270 single-core in
Geekbench 5 against about 1000-1100 for this machine's Xeon class, hence 1/4. A quota limits
throughput, not speed (a short burst runs at full speed), so the report also scales the
loop's own figures by 1 / fraction. Needs root and a writable /sys/fs/cgroup/cpu; otherwise
it is not measured, and says why.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from usv_companion.benchmarks.missions import CONFIG_DIR
from usv_companion.benchmarks.service_loop import service_loop
from usv_companion.benchmarks.steps import step_scaling

#: One Raspberry Pi 4 core as a fraction of one core of this machine (see the docstring).
PI_CORE_FRACTION = 0.25
CPU_CGROUP = Path("/sys/fs/cgroup/cpu")
#: The CFS period of the quota (µs): short, so the slow-down is even, not bursts (the
#: kernel takes a quota of at least 1 ms, hence 4 ms for a quarter).
PERIOD_US = 4000


@contextlib.contextmanager
def slowed(fraction: float, root: Path = CPU_CGROUP) -> Iterator[Path]:
    """This process in a cgroup limited to `fraction` of a core; OSError if not possible."""
    group = root / f"usv-companion-bench-{os.getpid()}"
    group.mkdir()
    try:
        (group / "cpu.cfs_period_us").write_text(f"{PERIOD_US}\n")
        (group / "cpu.cfs_quota_us").write_text(f"{round(fraction * PERIOD_US)}\n")
        (group / "cgroup.procs").write_text(f"{os.getpid()}\n")
        yield group
    finally:
        with contextlib.suppress(OSError):
            (root / "cgroup.procs").write_text(f"{os.getpid()}\n")
        with contextlib.suppress(OSError):
            group.rmdir()


def release(proc: subprocess.Popen, root: Path = CPU_CGROUP) -> None:
    """Move a child (the SITL) back out of the slowed cgroup."""
    (root / "cgroup.procs").write_text(f"{proc.pid}\n")


def pi_figures(config_dir: Path = CONFIG_DIR, seconds: float = 10.0) -> dict[str, Any]:
    """Step timings (1, 3, 10, 20 targets) and the service loop on an emulated Pi 4 core."""
    try:
        with slowed(PI_CORE_FRACTION):
            steps = step_scaling(config_dir, counts=(1, 3, 10, 20), n_steps=1000)
            loop = service_loop(config_dir, seconds, on_sitl=release)
    except OSError as e:
        return {"measured": False, "note": f"not measured (no CPU cgroup: {e.strerror})"}
    return {
        "measured": True,
        "core_fraction": PI_CORE_FRACTION,
        "period_us": PERIOD_US,
        "step_vs_targets": steps,
        "service_loop": loop,
    }
