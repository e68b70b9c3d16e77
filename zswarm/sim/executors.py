"""Where a sweep's runs execute: a local process pool, or a Dask cluster.

Both give the sweep one thing, `imap_unordered(fn, items)`: each item's
result as soon as it is ready. Everything else (the results file, resuming,
seeds, progress) is the sweep's own code, the same for both. The Dask
executor needs the optional extra `cluster`, imported only with `--dask`; it
checks that every worker runs the same zswarm (version, numerics and source)
before anything runs, and each task checks again on its worker.
docs/cluster.md, "What is sent where".
"""

from __future__ import annotations

import functools
import hashlib
import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Iterator, Sequence
from functools import partial
from pathlib import Path
from typing import Any, Protocol, TypeVar

from zswarm.params import ParamError

T = TypeVar("T")
R = TypeVar("R")

CONNECT_TIMEOUT_S = 10.0  # to reach the scheduler, and then to see a first worker
INSTALL_HINT = "pip install -e '.[cluster]' (or pip install 'dask[distributed]')"


class ClusterError(ParamError):
    """The cluster cannot run this sweep: unreachable, no workers, or other code on a worker."""


class Executor(Protocol):
    slots: int  # runs that execute at once

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]: ...

    def describe(self) -> str: ...

    def close(self) -> None: ...


class LocalPool:
    """`workers` processes on this machine (spawned: fork is unsafe beside Zenoh
    sessions and numba threads); one worker runs in this process."""

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and workers < 1:
            raise ParamError(f"workers={workers} is not allowed: at least 1")
        self.slots = workers or os.cpu_count() or 1

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        n = min(self.slots, len(items))
        if n <= 1:
            yield from map(fn, items)
            return
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(n, initializer=_ignore_sigint) as pool:
            yield from pool.imap_unordered(fn, items)

    def describe(self) -> str:
        return f"{self.slots} local process(es)"

    def close(self) -> None:
        pass  # each imap_unordered's pool is closed when it ends


def _ignore_sigint() -> None:
    # Ctrl-C is the parent's to handle: it stops the pool, and what finished
    # is already in the results file.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def identity() -> dict[str, Any]:
    """What must match between the submitting process and every worker: the
    version, the numerics, and a hash of the source (which tells apart two
    commits, or local edits, under one version number)."""
    from zswarm import version
    from zswarm.core import NUMERICS_VERSION

    return {"zswarm": version.__version__, "numerics": NUMERICS_VERSION, "source": source_digest()}


@functools.cache
def source_digest() -> str:
    """A short hash of every .py file of the installed zswarm package, by relative path."""
    root = Path(__file__).resolve().parent.parent  # the zswarm package
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def _checked(expect: dict[str, Any], fn: Callable[[T], R], item: T) -> R:
    got = identity()
    if got != expect:
        raise ClusterError(f"this worker runs {_show(got)}, the client {_show(expect)}")
    return fn(item)


def _show(ident: dict[str, Any]) -> str:
    return f"zswarm {ident['zswarm']} (numerics {ident['numerics']}, source {ident['source']})"


class DaskCluster:
    """Runs on the workers of the Dask scheduler at `address` (tcp://host:port)."""

    def __init__(self, address: str, timeout: float | None = None) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ParamError(f"--dask needs Dask, which is not installed: {INSTALL_HINT}") from None
        timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
        self.address = address
        _reach(address, timeout)
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(
                f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {exc}"
            ) from None
        try:
            self._check_workers(timeout)
        except BaseException:
            self.client.close()
            raise
        self.slots = max(1, sum(self.client.nthreads().values()))

    def _check_workers(self, timeout: float) -> None:
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ClusterError(
                f"the Dask scheduler at {self.address} has no workers (waited {timeout:g} s): "
                "start some with `dask worker " + self.address + "`"
            ) from None
        mine = identity()
        seen = self.client.run(identity, on_error="return")
        bad = []
        for worker, ident in sorted(seen.items()):
            if isinstance(ident, BaseException):
                bad.append(f"{worker}: cannot run zswarm ({type(ident).__name__}: {ident})")
            elif ident != mine:
                bad.append(f"{worker}: {_show(ident)}")
        if bad:
            raise ClusterError(
                f"workers of {self.address} do not run this process's {_show(mine)}; install the same "
                "zswarm on every machine:\n  " + "\n  ".join(bad)
            )

    def imap_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        from distributed import CancelledError, KilledWorker, as_completed

        if not items:
            return
        task = partial(_checked, identity(), fn)
        futures = self.client.map(task, items, pure=False)
        try:
            for future in as_completed(futures, loop=self.client.loop):
                try:
                    yield future.result()
                except KilledWorker as exc:
                    raise ClusterError(
                        f"workers kept dying while running one run ({exc}); the runs that "
                        "finished are saved: run the same command again to resume"
                    ) from None
                except CancelledError:
                    raise ClusterError(
                        f"the Dask scheduler at {self.address} dropped the runs (lost or restarted); "
                        "the runs that finished are saved: run the same command again to resume"
                    ) from None
        finally:
            # Stopped early (Ctrl-C, a failed run): drop what is still queued,
            # so the cluster does not go on computing results nobody saves.
            self.client.cancel(futures)

    def describe(self) -> str:
        return f"the Dask cluster at {self.address} ({self.slots} worker thread(s))"

    def close(self) -> None:
        self.client.close()


def _reach(address: str, timeout: float) -> None:
    """Refuse a malformed address, and fail at once on a refused or unknown
    host, instead of letting the client retry for the whole timeout."""
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls"):
            return  # other transports: the client's own connect decides
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise ClusterError(
            f"--dask {address!r} is not a scheduler address like tcp://host:8786: {exc}"
        ) from None
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def connect(address: str | None, workers: int | None = None) -> LocalPool | DaskCluster:
    """The executor the command-line flags ask for: Dask at `address`, else a local pool."""
    if address is None:
        return LocalPool(workers)
    if workers is not None:
        raise ParamError(
            "--workers and --dask together: --workers sets local processes, and with --dask "
            "the cluster's workers run the runs; give one or the other"
        )
    return DaskCluster(address)
