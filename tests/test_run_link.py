"""`run` and `preflight` on a UDP port already in use: one line naming the port, no traceback,
exit status 2, and the run folder's logs closed."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from test_service_e2e import mission_file

from usv_companion.mavlink.transport import listen_error


@pytest.mark.parametrize("command", ["run", "preflight"])
def test_a_udp_port_in_use_is_one_line_naming_it(tmp_path: Path, command: str) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        argv = [sys.executable, "-m", "usv_companion", command, str(mission_file(tmp_path)),
                "--connect", f"udpin:0.0.0.0:{port}"]  # fmt: skip
        if command == "run":
            argv += ["--out", str(tmp_path / "run")]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"error: UDP port {port} is already in use on 0.0.0.0")
    if command == "run":
        log = (tmp_path / "run" / "service.log").read_text()
        assert "listening on" not in log  # it never listened


def test_a_port_in_use_is_named_whichever_event_loop_raised() -> None:
    """asyncio raises the system's error; uvloop an error of its own from it."""
    system = OSError(98, "Address already in use")
    uvloop_error = OSError("could not bind to local_addr ('0.0.0.0', 14550)")
    uvloop_error.__cause__ = system
    for e in (system, uvloop_error):
        assert str(listen_error("0.0.0.0", 14550, e)).startswith(
            "UDP port 14550 is already in use on 0.0.0.0"
        )
    other = OSError("could not bind")
    other.__cause__ = OSError(99, "Cannot assign requested address")
    assert str(listen_error("10.9.9.9", 5, other)) == (
        "cannot listen on UDP 10.9.9.9:5: Cannot assign requested address"
    )
