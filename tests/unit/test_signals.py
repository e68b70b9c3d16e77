"""A signal that ends a process is raised after a condition wait, with its lock held again (net.signals)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator

import pytest

from zswarm.net import signals


@pytest.fixture
def installed() -> Iterator[None]:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    signals.install()
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def kill_self_soon(signum: int, after_s: float) -> threading.Thread:
    sender = threading.Thread(target=lambda: (time.sleep(after_s), os.kill(os.getpid(), signum)))
    sender.start()
    return sender


@pytest.mark.parametrize(("signum", "raised"), [(signal.SIGTERM, SystemExit), (signal.SIGHUP, SystemExit),
                                                 (signal.SIGINT, KeyboardInterrupt)])  # fmt: skip
def test_a_signal_during_a_wait_is_raised_after_it_and_the_with_block_releases_cleanly(
    installed: None, signum: int, raised: type[BaseException]
) -> None:
    lock = threading.Lock()
    cond = threading.Condition(lock)
    sender = kill_self_soon(signum, 0.05)
    began = time.monotonic()
    with pytest.raises(raised) as info, cond:
        signals.wait(cond, 0.5)
    sender.join()
    # The wait ran to its timeout (the signal was held back), and the lock
    # was released once, by the `with`: no "release unlocked lock".
    assert time.monotonic() - began >= 0.45
    assert not lock.locked()
    if raised is SystemExit:
        assert info.value.code == 128 + signum


def test_a_signal_outside_a_wait_is_raised_at_once(installed: None) -> None:
    with pytest.raises(SystemExit):
        kill_self_soon(signal.SIGTERM, 0.0)
        time.sleep(1.0)  # the handler runs here, on the main thread


def test_a_wait_without_a_signal_returns_what_the_condition_says(installed: None) -> None:
    cond = threading.Condition()
    threading.Timer(0.05, lambda: _notify(cond)).start()
    with cond:
        assert signals.wait(cond, 2.0) is True
    with cond:
        assert signals.wait(cond, 0.01) is False


def _notify(cond: threading.Condition) -> None:
    with cond:
        cond.notify()
