"""Whether the processes of one swarm run the same parameters and the same wire.

This module owns the check (docs/runtime.md, "Processes started by hand
must agree"): `AgentGate`, through which the world admits an agent only once
its Info says it runs the world's wire and parameters, and `WorldCheck`,
with which every other process asks the world's Info whenever the world's
token appears and ends with `ParamsDiffer` when it disagrees. Questions are
asked on threads of their own (`spawn`): a Zenoh get waits for replies that
Zenoh's thread delivers, and token events arrive on that very thread.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

from zswarm import wire
from zswarm.net.lifecycle import ParentWatch, Waiting, log
from zswarm.net.transport import PresenceHandler, Transport
from zswarm.params import ParamError, Params

INFO_WAIT = 2.0  # seconds to wait for the answers to one Info question
RETRY = 1.0  # seconds before a process that did not answer is asked again
NOTE_EVERY = 30.0  # seconds between log lines about a process that still does not answer
ORDER = {f.name: n for n, f in enumerate(dataclasses.fields(Params))}

Spawn = Callable[[Callable[[], None]], None]


def on_a_thread(fn: Callable[[], None]) -> None:
    threading.Thread(target=fn, name="agreement", daemon=True).start()


class ParamsDiffer(ParamError):
    """This process runs other parameters, or another wire, than the world."""


def _show(value: object) -> str:
    return "(none)" if value is None else repr(value) if isinstance(value, str) and not value else str(value)


def disagreement(mine: Params, theirs: wire.Info, them: str, me: str) -> str | None:
    """None when `theirs` runs this wire and `mine`; else what differs, in
    words: ``k = 20 (world), 5 (this agent)``, or the two wire versions."""
    if theirs.wire != wire.VERSION:
        return (f"the wire differs: version {theirs.wire} ({them}), {wire.VERSION} ({me}); run one zswarm "
                "version on every node (zswarm doctor lists them)")  # fmt: skip
    if theirs.params == mine.digest():
        return None
    ours, other = mine.to_dict(), theirs.values
    names = sorted(ours.keys() | other.keys(), key=lambda n: (ORDER.get(n, len(ORDER)), n))
    said = [f"{n} = {_show(other.get(n))} ({them}), {_show(ours.get(n))} ({me})"
            for n in names if other.get(n) != ours.get(n)]  # fmt: skip
    return ", ".join(said) or f"parameter digest {theirs.params!r} ({them}), {mine.digest()!r} ({me})"


def _infos(replies: list[bytes]) -> list[wire.Info]:
    out = []
    for raw in replies:
        try:
            out.append(wire.decode_info(raw))
        except wire.WireError:
            continue
    return out


class WorldCheck:
    """Asks the world's Info each time the world's token appears; when the
    world disagrees, `error` holds a `ParamsDiffer` (also handed to
    `on_differ`, which a reactor's `fail` raises on the main thread) and
    `check()` raises it. `me` names this process in the message ("this
    agent"). While no world is alive it says so (`lifecycle.Waiting`:
    ``waiting for the world of swarm 'lab' (5 s)``)."""

    def __init__(self, transport: Transport, keys: wire.Keys, params: Params, me: str,
                 log: Callable[[str], None], on_differ: Callable[[BaseException], None] | None = None,
                 spawn: Spawn = on_a_thread) -> None:  # fmt: skip
        self.transport, self.keys, self.params, self.me = transport, keys, params, me
        self.log, self.on_differ, self.spawn = log, on_differ, spawn
        self.error: ParamsDiffer | None = None
        self.agreed = 0  # worlds found to agree (a restarted world is asked again)
        self._lock = threading.Lock()
        self._seen = 0  # the world's token appearances, to drop the questions of an older one
        self._present = False
        self._waiting: Waiting | None = None

    def follow(self) -> None:
        self._wait()
        self.transport.follow(self.keys.world_alive, self.on_world)

    def _wait(self) -> None:
        self._waiting = Waiting("", f"the world of swarm {self.keys.swarm!r}", [],
                                say=lambda _name, text: self.log(text), found="found")  # fmt: skip
        self._waiting.__enter__()

    def on_world(self, key: str, present: bool) -> None:
        with self._lock:
            self._present = present
            if not present:
                if self._waiting is None:
                    self._wait()
                return
            waiting, self._waiting = self._waiting, None
            self._seen += 1
            seen = self._seen
        if waiting is not None:
            waiting.stop()
        self.spawn(lambda: self.ask(seen))

    def _current(self, seen: int) -> bool:
        with self._lock:
            return self._present and self._seen == seen

    def ask(self, seen: int) -> None:
        began, noted = time.monotonic(), None
        while self._current(seen):
            try:
                infos = _infos(self.transport.get(self.keys.info("world"), b"", INFO_WAIT))
            except Exception:  # the session closing under it: nothing left to check
                return
            if infos:
                self.judge(infos)
                return
            now = time.monotonic()
            if noted is None or now - noted >= NOTE_EVERY:
                noted = now
                self.log(
                    f"the world answers no Info question ({now - began:.0f} s): its parameters are not "
                    "checked yet (an older zswarm, or access control without the Info rules)"
                )
            time.sleep(RETRY)

    def judge(self, infos: list[wire.Info]) -> None:
        for info in infos:
            why = disagreement(self.params, info, "world", self.me)
            if why is not None:
                err = ParamsDiffer(f"parameters differ from the world's: {why}")
                if why.startswith("the wire differs"):
                    err = ParamsDiffer(why)
                with self._lock:
                    self.error = err
                if self.on_differ is not None:
                    self.on_differ(err)
                return
        with self._lock:
            self.agreed += 1

    def check(self) -> None:
        """Raise the disagreement found, if any (from the main thread)."""
        with self._lock:
            err = self.error
        if err is not None:
            raise err


class AgentGate:
    """The world's door: an agent's token reaches `forward` (the world
    logic's presence handler) only once its Info says it runs the world's
    wire and parameters. A departure is forwarded at once, and only for an
    agent that was let in; a question still open when the agent leaves (or
    comes again) is dropped. An agent that does not answer is asked again
    every RETRY seconds while its token is up; one that disagrees is
    refused (`refuse(id, why)`: a log line and an Event) until its token
    comes again."""

    def __init__(self, transport: Transport, keys: wire.Keys, params: Params, forward: PresenceHandler,
                 log: Callable[[str], None], refuse: Callable[[int, str], None],
                 spawn: Spawn = on_a_thread) -> None:  # fmt: skip
        self.transport, self.keys, self.params, self.forward = transport, keys, params, forward
        self.log, self.refuse, self.spawn = log, refuse, spawn
        self._lock = threading.Lock()
        self._seen: dict[int, int] = {}  # id -> token appearances, to drop the answers of an older one
        self._present: set[int] = set()
        self.admitted: set[int] = set()
        self.refused: set[int] = set()

    def on_alive(self, key: str, present: bool) -> None:
        try:
            i = self.keys.agent_id(key, "alive")
        except wire.WireError:
            return  # not an agent's token: nothing the world follows
        if not 0 <= i < self.params.n_agents:
            self.forward(key, present)  # the logic refuses and counts it
            return
        with self._lock:
            if not present:
                self._present.discard(i)
                self.refused.discard(i)
                if i in self.admitted:
                    self.admitted.discard(i)
                    self.forward(key, False)  # under the lock: a join of the same id cannot overtake it
                return
            if i in self._present:
                return  # the same token again (a router's replay): its question is open or answered
            self._present.add(i)
            seen = self._seen[i] = self._seen.get(i, 0) + 1
        self.spawn(lambda: self.ask(i, key, seen))

    def _current(self, i: int, seen: int) -> bool:
        return i in self._present and self._seen.get(i) == seen

    def ask(self, i: int, key: str, seen: int) -> None:
        began, noted = time.monotonic(), None
        while True:
            with self._lock:
                if not self._current(i, seen):
                    return
            failed = None
            try:
                infos = _infos(self.transport.get(self.keys.info(f"agent/{i}"), b"", INFO_WAIT))
            except Exception as exc:
                if getattr(self.transport, "closed", False):
                    return  # the session closing under it: the process ends
                infos, failed = [], exc  # asked again: an agent is never left waiting unsaid
            if infos:
                break
            now = time.monotonic()
            if noted is None or now - noted >= NOTE_EVERY:
                noted = now
                cause = (f"the question failed ({type(failed).__name__}: {failed})" if failed is not None
                         else "an older zswarm, or access control without the Info rules")  # fmt: skip
                self.log(f"agent {i} answers no Info question ({now - began:.0f} s): not admitted until it "
                         f"does ({cause})")
            time.sleep(RETRY)
        whys = [disagreement(self.params, info, f"agent {i}", "world") for info in infos]
        why = next((w for w in whys if w is not None), None)
        with self._lock:
            if not self._current(i, seen):
                return
            if why is None:
                self.admitted.add(i)
                self.forward(key, True)
                return
            self.refused.add(i)
        self.refuse(i, why)


def check_world(transport: Transport, keys: wire.Keys, params: Params, me: str, name: str, *,
                on_differ: Callable[[BaseException], None] | None = None,
                watch: ParentWatch | None = None) -> WorldCheck:  # fmt: skip
    """A process's `WorldCheck`, following the world, its lines on this
    process's log (`name`); its disagreement goes to `on_differ` (a
    reactor's `fail`) or is raised by `watch.check()` (a tool's loop)."""
    check = WorldCheck(transport, keys, params, me, lambda text: log(name, text), on_differ)
    check.follow()
    if watch is not None:
        watch.also(check.check)
    return check
