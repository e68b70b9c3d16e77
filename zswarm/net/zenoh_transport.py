"""The Zenoh implementation of the transport seam (`transport.Transport`).

This module owns how a process's publications and subscriptions map onto
one `zenoh.Session`: the QoS of each kind of publication, direct callbacks
that run on the Zenoh thread that received the sample (each must be short
and never wait for another thread), that thread's Python state, the linger
guard (`LingerGuard`) and undeclaring everything at close. It builds no
config (`zconfig`) and knows no key or message (`wire`). docs/runtime.md,
"The transport seam" and "The reading model".
"""

from __future__ import annotations

import _socket as socket  # two constants: the C module, without socket.py's imports
import contextlib
import ctypes
import os
import threading
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

import zenoh

from zswarm.net.transport import Answer, Closeable, Handler, PresenceHandler, Publisher, QoS

QOS: dict[QoS, dict[str, Any]] = {
    # Lockstep observations, states and commands must arrive: express with
    # DROP loses messages in bursts, so BLOCK, at a high priority.
    QoS.CONTROL: {
        "congestion_control": zenoh.CongestionControl.BLOCK,
        "priority": zenoh.Priority.INTERACTIVE_HIGH,
    },
    QoS.MONITOR: {"congestion_control": zenoh.CongestionControl.BLOCK, "priority": zenoh.Priority.DATA_LOW},
    QoS.STATS: {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.BACKGROUND},
}

T = TypeVar("T")
FDS = "/proc/self/fd"
_KEPT_STATES: set[int] = set()
_get_ident = threading.get_ident


def _keep_thread_state() -> None:
    """Hold one more reference to this thread's Python state, never dropped.

    A Zenoh thread has no Python state, and zenoh-python makes and destroys
    one around every callback (a page fault and some microseconds a
    sample). PyGILState_Ensure nests, and the state lives while its count is
    above zero: one call that is never undone keeps it for good.
    """
    ctypes.pythonapi.PyGILState_Ensure()
    _KEPT_STATES.add(_get_ident())


def direct(callback: Callable[[T], None]) -> zenoh.handlers.Callback[T]:
    """A handler that runs `callback` on the Zenoh thread that received the
    sample (or event; zenoh-python's `indirect=False`), keeping that
    thread's Python state from its first sample on. Zenoh only logs what it
    raises."""

    def on_sample(sample: T) -> None:
        if _get_ident() not in _KEPT_STATES:
            _keep_thread_state()
        callback(sample)

    return zenoh.handlers.Callback(on_sample, indirect=False)


class _Linger(ctypes.Structure):
    _fields_ = [("l_onoff", ctypes.c_int), ("l_linger", ctypes.c_int)]


class LingerGuard:
    """Clears SO_LINGER on this process's sockets (Linux; elsewhere it does
    nothing). The module's docstring says why; `ZenohTransport` sweeps each
    time its session adds a link."""

    def __init__(self) -> None:
        self.cleared = 0  # sockets whose linger it cleared
        self._libc = ctypes.CDLL(None, use_errno=True) if os.path.isdir(FDS) else None

    def on_link(self, event: zenoh.LinkEvent) -> None:
        if event.kind == zenoh.SampleKind.PUT:
            self.sweep()

    def sweep(self) -> int:
        """Clear the linger of every socket that has one; how many it cleared."""
        if self._libc is None:
            return 0
        done = 0
        for name in os.listdir(FDS):
            with contextlib.suppress(OSError):
                if not os.readlink(f"{FDS}/{name}").startswith("socket:"):
                    continue
                fd, linger = int(name), _Linger()
                size = ctypes.c_uint32(ctypes.sizeof(linger))
                # ctypes on the bare fd: a Python socket object would close it when collected.
                got = self._libc.getsockopt(fd, socket.SOL_SOCKET, socket.SO_LINGER,
                                            ctypes.byref(linger), ctypes.byref(size))  # fmt: skip
                if got == 0 and linger.l_onoff:
                    off = _Linger(0, 0)
                    if self._libc.setsockopt(fd, socket.SOL_SOCKET, socket.SO_LINGER,
                                             ctypes.byref(off), ctypes.sizeof(off)) == 0:  # fmt: skip
                        done += 1
        self.cleared += done
        return done


class _Declared:
    def __init__(self, undeclare: Callable[[], None]) -> None:
        self._undeclare: Callable[[], None] | None = undeclare

    def close(self) -> None:
        undeclare, self._undeclare = self._undeclare, None
        if undeclare is not None:
            with contextlib.suppress(Exception):  # a session closing under it
                undeclare()


class ZenohTransport:
    """A process's transport over its Zenoh session.

    Everything declared is kept (Zenoh undeclares some objects when they
    are garbage-collected) and undeclared by `close`, newest first, before
    the session closes; closing the session sends what is still queued.
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._held: list[_Declared] = []
        self.linger_guard = LingerGuard()
        links = session.info.declare_link_events_listener(direct(self.linger_guard.on_link), history=True)
        self._hold(links.undeclare)

    def _hold(self, undeclare: Callable[[], None]) -> _Declared:
        declared = _Declared(undeclare)
        self._held.append(declared)
        return declared

    def publisher(self, key: str, qos: QoS) -> Publisher:
        pub = self.session.declare_publisher(key, **QOS[qos])
        self._hold(pub.undeclare)
        return pub

    def subscribe(self, key_expr: str, handler: Handler, *, remote_only: bool = False) -> Closeable:
        fixed = key_expr if "*" not in key_expr else None

        def on_sample(sample: zenoh.Sample) -> None:  # `direct`, inlined: once per message
            if _get_ident() not in _KEPT_STATES:
                _keep_thread_state()
            # A key without wildcards is the only key its samples can carry,
            # and building it from the sample costs two Zenoh objects.
            handler(fixed or str(sample.key_expr), sample.payload.to_bytes())

        opts = {"allowed_origin": zenoh.Locality.REMOTE} if remote_only else {}
        callback = zenoh.handlers.Callback(on_sample, indirect=False)
        return self._hold(self.session.declare_subscriber(key_expr, callback, **opts).undeclare)

    def follow(self, key_expr: str, handler: PresenceHandler) -> Closeable:
        def on_token(sample: zenoh.Sample) -> None:
            handler(str(sample.key_expr), sample.kind != zenoh.SampleKind.DELETE)

        sub = self.session.liveliness().declare_subscriber(key_expr, direct(on_token), history=True)
        return self._hold(sub.undeclare)

    def token(self, key: str) -> Closeable:
        return self._hold(self.session.liveliness().declare_token(key).undeclare)

    def expect(self, keys: Iterable[str]) -> Closeable:
        """Declare the concrete keys a wildcard subscription will receive on.

        Zenoh matches a declared key against the session's subscriptions once
        and keeps the answer; a key it has not seen declared is matched again
        for every sample.
        """
        declared = [self.session.declare_keyexpr(k) for k in keys]

        def undeclare() -> None:
            for k in declared:
                self.session.undeclare(k)

        return self._hold(undeclare)

    def queryable(self, key: str, answer: Answer) -> Closeable:
        """A plain callable handler, so answering runs on a Python thread of
        its own, not on the Zenoh thread that receives samples."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload
            try:
                for reply in answer(payload.to_bytes() if payload is not None else b""):
                    query.reply(key, reply)
            finally:
                query.drop()  # the asker's get ends with the last reply

        return self._hold(self.session.declare_queryable(key, on_query).undeclare)

    @property
    def closed(self) -> bool:
        return bool(self.session.is_closed())

    def get(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        """Every reply: no consolidation (the default keeps one per key)."""
        replies = self.session.get(
            key, payload=payload, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
        )
        out = []
        for reply in replies:
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    def close(self) -> None:
        for declared in reversed(self._held):
            declared.close()
        self._held.clear()
        self.session.close()
