"""The sd_notify protocol (systemd's `Type=notify`), with the standard library only.

systemd passes a Unix datagram socket in `$NOTIFY_SOCKET`: a filesystem path, or an abstract
socket when the value starts with '@'. A notification is one datagram of newline-separated
`KEY=VALUE` lines: `READY=1` (start-up finished), `WATCHDOG=1` (keep-alive), `STATUS=text`
(shown by `systemctl status`), `STOPPING=1`, `EXTEND_TIMEOUT_USEC=n` (the start-up is alive:
give it n more microseconds). With `WatchdogSec=` set, `$WATCHDOG_USEC` holds the timeout
(and `$WATCHDOG_PID`, when set, the process it is meant for); sd_watchdog_enabled(3)
recommends a keep-alive at half of it, which `watchdog_interval_s` is.

Without `$NOTIFY_SOCKET` the `Notifier` is disabled: every call returns False at once and no
socket is ever made. Sending never blocks (the socket is non-blocking) and never raises: a
datagram that cannot be sent is reported by a False return (the first failure is logged), so
that a caller can try an important one again later.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger("usv_companion.systemd")


def _address(value: str | None) -> str | None:
    """The socket address of a `$NOTIFY_SOCKET` value, or None if it is not one we speak."""
    if not value:
        return None
    if value.startswith("@"):
        return "\0" + value[1:]  # Linux abstract namespace
    if value.startswith("/"):
        return value
    return None  # relative paths are refused by libsystemd too; vsock: is for VMs


def _watchdog_usec(environ: Mapping[str, str], pid: int) -> int | None:
    """`$WATCHDOG_USEC` if the watchdog is meant for process `pid` (as sd_watchdog_enabled)."""
    try:
        usec = int(environ.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    if usec <= 0:
        return None
    owner = environ.get("WATCHDOG_PID")
    if owner:
        try:
            if int(owner) != pid:
                return None
        except ValueError:
            return None
    return usec


class Notifier:
    """Notifications to the service manager (see the module docstring)."""

    def __init__(self, socket_path: str | None = None, watchdog_usec: int | None = None) -> None:
        self.socket_path = socket_path
        self._address = _address(socket_path)
        self.watchdog_usec = watchdog_usec if watchdog_usec and watchdog_usec > 0 else None
        self._sock: socket.socket | None = None
        self._warned = False
        self.sent = 0  # datagrams handed to the socket
        self.failed = 0  # datagrams that could not be sent

    @classmethod
    def from_environment(
        cls, environ: Mapping[str, str] | None = None, pid: int | None = None
    ) -> Notifier:
        """The notifier `$NOTIFY_SOCKET` and `$WATCHDOG_USEC` describe (disabled if unset)."""
        env = os.environ if environ is None else environ
        return cls(
            env.get("NOTIFY_SOCKET"), _watchdog_usec(env, os.getpid() if pid is None else pid)
        )

    @property
    def enabled(self) -> bool:
        """True when there is a service manager to notify."""
        return self._address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """How often to send WATCHDOG=1: half the watchdog timeout (None: no watchdog)."""
        if self._address is None or self.watchdog_usec is None:
            return None
        return self.watchdog_usec / 2e6

    def notify(self, *fields: str) -> bool:
        """Send `KEY=VALUE` fields in one datagram; True if it was handed to the socket."""
        if self._address is None:
            return False
        data = "\n".join(fields).encode("utf-8", "replace")
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._sock.setblocking(False)
            self._sock.sendto(data, self._address)
        except OSError as e:  # no listener, queue full (EAGAIN), permission
            self.failed += 1
            if not self._warned:
                self._warned = True
                log.warning("sd_notify to %s failed: %s (not repeated)", self.socket_path, e)
            return False
        self.sent += 1
        return True

    def ready(self) -> bool:
        return self.notify("READY=1")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        """STATUS=text (one line: newlines become spaces)."""
        return self.notify("STATUS=" + " ".join(text.splitlines()))

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def extend_timeout(self, usec: int) -> bool:
        """EXTEND_TIMEOUT_USEC=usec: the start-up (or stop) is alive, allow usec more."""
        return self.notify(f"EXTEND_TIMEOUT_USEC={int(usec)}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
