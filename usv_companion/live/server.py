"""The live page's HTTP server: asyncio streams, Server-Sent Events, on the service's loop.

Why the standard library: the page needs a handful of GET routes, one stream pushed one
way (server to browser) and two POSTs. Server-Sent Events are plain HTTP (`EventSource` in
every browser, reconnecting by itself, passed through BlueOS's nginx as any response), so
asyncio's streams serve them in a few dozen lines inside the service's own event loop, with
no thread and no dependency to install on the boat's Pi. A WebSocket would only add the
upgrade handshake and framing for a direction the page does not use.

Routes (every URL the page uses is relative, so BlueOS can serve it under a path prefix):
  GET  /  (or /index.html), /live.js, /live.css   the page (package data, no CDN)
  GET  /api/state                                 one snapshot (JSON), all history held
  GET  /api/events                                SSE: a snapshot, then every 1/rate_hz s
                                                  the samples since the last one
  POST /api/pause, /api/continue                  with the operator token in the header
                                                  `X-Operator-Token` (or `Authorization:
                                                  Bearer`): as MAV_CMD_DO_PAUSE_CONTINUE;
                                                  403 when no token is configured
                                                  (read-only), 401 for a wrong one
  GET  /register_service                          what BlueOS's helper reads (`live.blueos`)
Anything else is 404 (a known path with another method, 405).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from usv_companion.live.state import LiveState
from usv_companion.schema import SetupError
from usv_companion.settings.service import LiveConfig

#: The static files of the page: route -> (package file, content type).
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/live.js": ("live.js", "text/javascript; charset=utf-8"),
    "/live.css": ("live.css", "text/css; charset=utf-8"),
}
#: Longest request head read (request line and headers).
MAX_HEAD = 16384
#: Seconds a client has to send its request head.
HEAD_TIMEOUT_S = 10.0
REASONS = {200: "OK", 400: "Bad Request", 401: "Unauthorized", 403: "Forbidden",
           404: "Not Found", 405: "Method Not Allowed"}  # fmt: skip


class LiveError(SetupError):
    """The live page cannot be served (the port is in use, the token file unreadable...)."""


def operator_token(cfg: LiveConfig) -> str | None:
    """The operator token `cfg` configures (None: read-only); LiveError if unusable."""
    if cfg.token_file is None:
        return cfg.token
    try:
        lines = Path(cfg.token_file).read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise LiveError(
            f"{cfg.token_file}: cannot read the operator token ({e.strerror})"
        ) from None
    token = lines[0].strip() if lines else ""
    if len(token) < 8:
        raise LiveError(f"{cfg.token_file}: an operator token has at least 8 characters")
    return token


def static_file(name: str) -> bytes:
    """One file of the page, from the package."""
    return resources.files("usv_companion.live").joinpath("static", name).read_bytes()


class LiveServer:
    """Serves one `LiveState` (see the module docstring).

    `refresh` is called before each push (the feed reads the engagement); `pause(True)` and
    `pause(False)` pause and continue; `register` is the /register_service answer.
    """

    def __init__(
        self,
        state: LiveState,
        cfg: LiveConfig,
        *,
        refresh: Callable[[], None] = lambda: None,
        pause: Callable[[bool], None] | None = None,
        token: str | None = None,
        register: dict[str, Any] | None = None,
    ) -> None:
        self.state = state
        self.cfg = cfg
        self.refresh = refresh
        self.pause = pause
        self.token = token
        self.register = register or {}
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self.port = cfg.port

    @property
    def url(self) -> str:
        """The page's address (for 0.0.0.0 or ::, on this machine)."""
        wildcard = {"0.0.0.0": "127.0.0.1", "::": "::1"}
        host = wildcard.get(self.cfg.address, self.cfg.address)
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/"

    async def start(self) -> None:
        """Listen; LiveError (one line) when the address or port cannot be had."""
        try:
            self._server = await asyncio.start_server(
                self._handle, self.cfg.address, self.cfg.port, limit=MAX_HEAD
            )
        except OSError as e:
            raise LiveError(
                f"live page: cannot listen on {self.cfg.address} port {self.cfg.port} "
                f"({e.strerror}; set live.port to a free port)"
            ) from None
        self.port = self._server.sockets[0].getsockname()[1]

    async def close(self) -> None:
        """Stop listening and end every open stream."""
        if self._server is None:
            return
        self._server.close()
        for w in list(self._writers):
            w.close()
        await self._server.wait_closed()
        self._server = None

    # ------------------------------------------------------------------ requests

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            method, path, headers = parse_head(head)
            await self._route(method, path, headers, writer)
        except (ValueError, asyncio.LimitOverrunError, asyncio.IncompleteReadError):
            with contextlib.suppress(ConnectionError):
                await respond(writer, 400, b"bad request\n")
        except (ConnectionError, TimeoutError):
            pass
        finally:
            self._writers.discard(writer)
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()

    async def _route(
        self, method: str, path: str, headers: dict[str, str], w: asyncio.StreamWriter
    ) -> None:
        gets = {*STATIC, "/api/state", "/api/events", "/register_service"}
        posts = {"/api/pause", "/api/continue"}
        if path not in gets | posts:
            return await respond(w, 404, b"not found\n")
        if (method != "GET" and path in gets) or (method != "POST" and path in posts):
            return await respond(w, 405, b"method not allowed\n")
        if path in STATIC:
            name, kind = STATIC[path]
            return await respond(w, 200, static_file(name), kind)
        if path == "/api/state":
            self.refresh()
            return await respond_json(w, 200, self.state.snapshot())
        if path == "/register_service":
            return await respond_json(w, 200, self.register)
        if path == "/api/events":
            return await self._stream(w)
        return await self._operator(path == "/api/pause", headers, w)

    async def _operator(
        self, pause: bool, headers: dict[str, str], w: asyncio.StreamWriter
    ) -> None:
        if self.token is None or self.pause is None:
            return await respond_json(w, 403, {"error": "read-only: no operator token is set"})
        given = headers.get("x-operator-token", "")
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given = given or auth[7:].strip()
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            return await respond_json(w, 401, {"error": "wrong or missing operator token"})
        self.pause(pause)
        return await respond_json(w, 200, {"paused": pause})

    async def _stream(self, w: asyncio.StreamWriter) -> None:
        w.write(
            b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n"
            b"X-Accel-Buffering: no\r\nConnection: keep-alive\r\n\r\n"
        )  # X-Accel-Buffering: nginx (BlueOS) passes each event on at once
        since = None
        period = 1.0 / self.cfg.rate_hz
        while not w.is_closing():
            self.refresh()
            snap = self.state.snapshot(since)
            since = snap["count"]
            w.write(b"data: " + dumps(snap) + b"\n\n")
            await w.drain()
            await asyncio.sleep(period)


def parse_head(head: bytes) -> tuple[str, str, dict[str, str]]:
    """(method, path without the query, lower-case headers) of a request head."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/"):
        raise ValueError("bad request line")
    headers = {}
    for line in lines[1:]:
        if line:
            name, sep, value = line.partition(":")
            if not sep:
                raise ValueError("bad header line")
            headers[name.strip().lower()] = value.strip()
    return parts[0], urlsplit(parts[1]).path or "/", headers


def dumps(obj: Any) -> bytes:
    """Compact JSON."""
    return json.dumps(obj, separators=(",", ":")).encode()


async def respond(
    w: asyncio.StreamWriter, status: int, body: bytes, kind: str = "text/plain; charset=utf-8"
) -> None:
    """One whole response, then the connection closes."""
    w.write(
        f"HTTP/1.1 {status} {REASONS[status]}\r\nContent-Type: {kind}\r\n"
        f"Content-Length: {len(body)}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n"
        .encode() + body
    )  # fmt: skip
    await w.drain()


async def respond_json(w: asyncio.StreamWriter, status: int, obj: Any) -> None:
    """One JSON response."""
    await respond(w, status, dumps(obj), "application/json")
