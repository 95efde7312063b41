"""Bounded run logs: which old run folders to delete when a service run starts.

The service's run folders live under one root (`run --runs ROOT`, default `runs/`) and are
named `<mission>-service-<YYYYmmdd-HHMMSS>[-<n>]` (`run_folder_name`). The rule, applied when a
run starts (`plan`, a pure function of its inputs):

- at most `keep_runs` run folders remain, the starting run's included;
- at least `min_free_bytes` stay free on the root's filesystem, as far as deleting run
  folders can make it so;
- the oldest folders go first (by the time in their names, then the sequence number); the
  starting run's folder is never deleted, nor anything else under the root: entries whose
  name is not a run folder's, files and symbolic links are left alone.

The thin filesystem part (`scan`, `free_bytes`, `apply`) measures folders (allocated blocks,
as `du`), reads the free space (`shutil.disk_usage`, the space available to the service's user)
and deletes; `apply` takes the free-space and delete functions as arguments, for tests.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("usv_companion.retention")

MB = 1_000_000

_RUN = re.compile(r"^(?P<mission>.+)-service-(?P<stamp>\d{8}-\d{6})(?:-(?P<seq>\d+))?$")


@dataclass(frozen=True)
class RunFolder:
    """One run folder: its name, when it started (from the name) and its size on disk."""

    name: str
    stamp: str  # YYYYmmdd-HHMMSS
    seq: int  # 0 for the first folder of that second, then 2, 3, ...
    size_bytes: int = 0

    @property
    def age_key(self) -> tuple[str, int, str]:
        """Sort key, oldest first."""
        return (self.stamp, self.seq, self.name)


@dataclass(frozen=True)
class Plan:
    """What to delete, oldest first, and the free space expected afterwards."""

    delete: tuple[RunFolder, ...]
    free_after_bytes: int
    short_bytes: int  # > 0: even so, this much is missing to min_free_bytes


def run_folder_name(mission: str, when: time.struct_time, seq: int = 0) -> str:
    """The name of a run folder started at `when` (seq > 0 when the name is taken)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", when)
    return f"{mission}-service-{stamp}" + (f"-{seq}" if seq else "")


def parse_run_folder(name: str, size_bytes: int = 0) -> RunFolder | None:
    """The run folder a name describes, or None if it is not a run folder's name."""
    m = _RUN.match(name)
    if m is None:
        return None
    return RunFolder(name, m["stamp"], int(m["seq"] or 0), size_bytes)


def plan(
    runs: Iterable[RunFolder],
    current: str,
    keep_runs: int,
    free_bytes: int,
    min_free_bytes: int,
) -> Plan:
    """Deletions that bring the run folders to `keep_runs` (the `current` run counted, existing
    or not) and the free space to `min_free_bytes`, oldest first, never `current`."""
    if keep_runs < 1:
        raise ValueError("keep_runs must be at least 1 (the current run)")
    others = sorted((r for r in runs if r.name != current), key=lambda r: r.age_key)
    delete: list[RunFolder] = []
    free = free_bytes
    for run in others:
        remaining = len(others) - len(delete) + 1  # + the current run
        if remaining <= keep_runs and free >= min_free_bytes:
            break
        delete.append(run)
        free += run.size_bytes
    return Plan(tuple(delete), free, max(0, min_free_bytes - free))


# ------------------------------------------------------------------ filesystem


def folder_size(path: Path) -> int:
    """Bytes allocated to the files under `path` (symbolic links not followed)."""
    total = 0
    for root, dirs, files in os.walk(path, followlinks=False):
        for name in [*files, *dirs]:
            try:
                st = os.lstat(os.path.join(root, name))
            except OSError:
                continue
            total += getattr(st, "st_blocks", 0) * 512 or st.st_size
    return total


def scan(root: Path) -> list[RunFolder]:
    """The run folders directly under `root` (real directories with a run folder's name)."""
    if not root.is_dir():
        return []
    found = []
    with os.scandir(root) as entries:
        for e in entries:
            if e.is_dir(follow_symlinks=False) and _RUN.match(e.name):
                run = parse_run_folder(e.name, folder_size(Path(e.path)))
                if run is not None:
                    found.append(run)
    return found


def free_bytes(path: Path) -> int:
    """Bytes available to this user on the filesystem holding `path`."""
    return shutil.disk_usage(path).free


def apply(
    root: Path,
    current: str,
    keep_runs: int,
    min_free_bytes: int,
    *,
    free: Callable[[Path], int] = free_bytes,
    remove: Callable[[Path], None] = shutil.rmtree,
) -> Plan:
    """Delete what `plan` says under `root`; log what was done. Returns the plan."""
    if not root.is_dir():
        return Plan((), 0, 0)
    p = plan(scan(root), current, keep_runs, free(root), min_free_bytes)
    for run in p.delete:
        try:
            remove(root / run.name)
        except OSError as e:
            log.warning("logs: could not delete old run %s: %s", run.name, e)
    if p.delete:
        freed = sum(r.size_bytes for r in p.delete)
        log.info("logs: deleted %d old run folder(s) under %s (%.0f MB): %s", len(p.delete),
                 root, freed / MB, ", ".join(r.name for r in p.delete))  # fmt: skip
    if p.short_bytes > 0:
        log.warning(
            "logs: %.0f MB free under %s, below logs.min_free_mb (%.0f MB), with no older run "
            "left to delete", free(root) / MB, root, min_free_bytes / MB,
        )  # fmt: skip
    return p
