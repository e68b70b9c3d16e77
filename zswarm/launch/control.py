"""The control endpoint of a running `zswarm up`, for `zswarm fault`.

This module owns the endpoint: `up` listens on a Unix socket in Linux's
abstract namespace and writes its name to `control.json` in the run
directory; `zswarm fault` reads that file, connects, sends one JSON request
line and reads one JSON reply line. Only a client of the same user (or root)
is answered (SO_PEERCRED). The socket's thread only queues requests: `up`'s
main thread applies them, since the processes it starts must be started from
that thread. docs/faults.md, "Live faults".
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import secrets
import socket
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CONTROL_FILE = "control.json"
MAX_REQUEST = 64 * 1024
REPLY_TIMEOUT = 30.0


class ControlError(RuntimeError):
    """No running `up` to ask, or it refused; the message says which."""


@dataclass
class Request:
    body: dict[str, Any]
    reply: queue.Queue[dict[str, Any]] = field(default_factory=lambda: queue.Queue(1))


class ControlServer:
    """The endpoint `up` serves while it runs; `pending()` hands out what came in."""

    def __init__(self, run_dir: Path, swarm: str) -> None:
        self.path = run_dir / CONTROL_FILE
        self.name = f"zswarm-{swarm}-{os.getpid()}-{secrets.token_hex(4)}"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind("\0" + self.name)
        self.sock.listen(8)
        self.sock.settimeout(0.25)
        self.queue: queue.Queue[Request] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="control", daemon=True)
        self._thread.start()
        self.path.write_text(json.dumps({"socket": self.name, "pid": os.getpid(), "swarm": swarm}) + "\n")

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with conn, contextlib.suppress(OSError, ValueError):
                self._answer(conn)

    def _answer(self, conn: socket.socket) -> None:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        _, uid, _ = struct.unpack("3i", creds)
        if uid not in (0, os.getuid()):
            _send(conn, {"ok": False, "error": "only the user running up (or root) may send faults"})
            return
        conn.settimeout(5.0)
        body = json.loads(_read_line(conn))
        if not isinstance(body, dict):
            _send(conn, {"ok": False, "error": "a request is a JSON object"})
            return
        req = Request(body)
        self.queue.put(req)
        try:
            _send(conn, req.reply.get(timeout=REPLY_TIMEOUT))
        except queue.Empty:
            _send(conn, {"ok": False, "error": "up did not answer in time"})

    def pending(self) -> list[Request]:
        out: list[Request] = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self.path.unlink()
        self.sock.close()
        self._thread.join(1.0)
        for req in self.pending():
            req.reply.put({"ok": False, "error": "up is ending"})


def _read_line(conn: socket.socket) -> str:
    data = b""
    while not data.endswith(b"\n"):
        chunk = conn.recv(4096)
        if not chunk:
            break
        data += chunk
        if len(data) > MAX_REQUEST:
            raise ValueError("request too long")
    return data.decode()


def _send(conn: socket.socket, reply: dict[str, Any]) -> None:
    conn.sendall((json.dumps(reply) + "\n").encode())


def request(run_dir: Path, body: dict[str, Any], timeout: float = REPLY_TIMEOUT + 5.0) -> dict[str, Any]:
    """Send one request to the `up` running in `run_dir`; its reply."""
    path = Path(run_dir) / CONTROL_FILE
    if not Path(run_dir).is_dir():
        raise ControlError(f"{run_dir} is not a run directory")
    try:
        info = json.loads(path.read_text())
        name, pid = str(info["socket"]), int(info["pid"])
    except FileNotFoundError:
        raise ControlError(f"no zswarm up is running in {run_dir} (no {CONTROL_FILE})") from None
    except (ValueError, KeyError, TypeError):
        raise ControlError(f"{path} is not a control file written by zswarm up") from None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        raise ControlError(f"the zswarm up of {run_dir} (pid {pid}) is no longer running") from None
    except PermissionError:
        pass
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout)
        try:
            s.connect("\0" + name)
        except OSError as exc:
            raise ControlError(f"cannot reach the zswarm up of {run_dir}: {exc.strerror or exc}") from None
        _send(s, body)
        line = _read_line(s)
    if not line:
        raise ControlError(f"the zswarm up of {run_dir} closed the connection without answering")
    reply = json.loads(line)
    if not isinstance(reply, dict):
        raise ControlError("the reply is not a JSON object")
    return reply
