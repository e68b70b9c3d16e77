"""The signals that end a process, raised where the closing code can run.

SIGTERM and SIGHUP become `SystemExit`, SIGINT `KeyboardInterrupt`; but not
inside `Condition.wait` on the main thread, where an exception raised by a
handler can land between the wait releasing its lock and taking it back:
the `with` block around it then releases a lock it does not hold and the
process ends on "release unlocked lock" instead of its clean exit. A wait
made through `wait` notes the signal and raises after the wait, with the
lock held again. Every such wait is short (a poll), so the exit is prompt.
docs/runtime.md, "Lifecycle and shutdown".
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

_waiting = False  # the main thread is inside `wait`
_pending: int | None = None  # the signal that came meanwhile


def _exception(signum: int) -> BaseException:
    if signum == signal.SIGINT:
        return KeyboardInterrupt()
    return SystemExit(128 + signum)


def _handle(signum: int, frame: FrameType | None) -> None:
    global _pending
    if _waiting:
        if _pending is None:
            _pending = signum
        return
    raise _exception(signum)


def install() -> None:
    """SIGTERM, SIGHUP and SIGINT end the process through an exception.

    SIGINT is set too: a process started in the background by a shell
    inherits an ignored SIGINT, and Ctrl-C or `kill -INT` must still stop it.
    """
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, _handle)


def wait(cond: threading.Condition, timeout: float) -> bool:
    """`cond.wait(timeout)` (the caller holds `cond`), with a signal that comes
    meanwhile raised after the wait instead of inside it: so a timeout
    always, and a short one."""
    global _waiting, _pending
    if threading.current_thread() is not threading.main_thread():
        return cond.wait(timeout)  # handlers run only on the main thread
    _waiting = True
    try:
        woken = cond.wait(timeout)
    finally:
        _waiting = False
    if _pending is not None:
        signum, _pending = _pending, None
        raise _exception(signum)
    return woken
