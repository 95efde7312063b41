"""Validate mission files; with --reference, print the config reference (Markdown)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from usv_companion.schema import reference
from usv_companion.settings.mission import Mission, MissionError, load_mission


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("missions", nargs="*", metavar="MISSION", help="mission YAML files")
    p.add_argument("--reference", action="store_true", help="print every key as a Markdown table")
    p.add_argument(
        "--update-readme",
        metavar="README",
        help="rewrite the config reference between the markers in this Markdown file",
    )


def reference_table() -> str:
    """The config reference as a Markdown table."""
    lines = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    for row in reference(Mission):
        lines.append(f"| `{row.key}` | {row.type} | {row.unit} | {row.default} | {row.doc} |")
    return "\n".join(lines)


START = "<!-- config-reference:start -->"
END = "<!-- config-reference:end -->"


def update_readme(path: Path) -> None:
    """Replace the text between START and END in `path` with the reference table."""
    text = path.read_text(encoding="utf-8")
    head, sep, rest = text.partition(START)
    _, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise SystemExit(f"{path}: markers {START} ... {END} not found")
    path.write_text(f"{head}{START}\n{reference_table()}\n{END}{tail}", encoding="utf-8")


def main(args: argparse.Namespace) -> int:
    if args.reference:
        print(reference_table())
    if args.update_readme:
        update_readme(Path(args.update_readme))
    status = 0
    for path in args.missions:
        try:
            m = load_mission(path)
        except MissionError as e:
            print(f"error: {e}", file=sys.stderr)
            status = 2
            continue
        print(f"{path}: ok ({m.name}, {len(m.targets)} target(s), trajectory {m.trajectory.type})")
    return status
