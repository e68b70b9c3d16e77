"""The monitor's process logic: the world's Tick facts, the runtime's
Events and the counters in, records of the run's log and a status line out.

This module owns the log's records (JSON Lines: a ``start`` record, each
tick exactly once and in order, every Event received or noticed, an ``end``
record), which ticks it trusts (`TickChain`: one that continues the
sequence it has logged; one further ahead waits while the world's tick
history is asked for those between), how many Events of each source it
logs (`event_gate.EventGate`, said in ``events_dropped``) and a restarted
monitor's resumption (`read_resume`). It reads no clock and touches no network (`monitor_node`
wires it). docs/runtime.md, "Logs"; docs/faults.md, "Timeline and report"
and "Which ticks the monitor logs".
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from zswarm import wire
from zswarm.net.counters import SwarmRefusals
from zswarm.net.event_gate import EVENT_BYTES, EventGate
from zswarm.net.transport import LOG, Note, Out
from zswarm.params import Params

if TYPE_CHECKING:  # given in by the driver: a monitor without a key never loads it
    from zswarm.security.attest import Verifier

RECORD = "record"  # the key of the log's records (a file, not the network)
STATUS = "status"  # the key of the status line (the terminal)
HISTORY = "history"  # the key of questions to the world's tick history (a query, not a put)

NOTHING: list[Out] = []  # returned, never changed

HISTORY_WAIT = 3.0  # seconds the driver waits for the replies of the world's tick history
HISTORY_TIMEOUT = 2 * HISTORY_WAIT  # then the logic settles the question, answered or not
# A question nobody answered is asked again this many times in all, this many
# seconds apart, before what it asked for is a gap: a monitor that has just
# connected can ask before the route to the world's history is in place.
HISTORY_ATTEMPTS = 4
HISTORY_RETRY = 0.5
MAX_PENDING = 4096  # ticks held ahead of the sequence while a gap is being filled
UNTRUSTED_BURST = 10  # untrusted_tick events recorded at once, then
UNTRUSTED_PERIOD = 1.0  # one per this many seconds (the rest are counted only)
KEEP_SUMS = 8192  # logged ticks whose sums are kept, to tell a repeat from a replay
# Open mode: rival ticks (another tick of a t already logged that follows a
# known tick too) kept as possible heads of the world's chain, for this many
# ticks back and at most this many per tick.
RIVAL_TICKS = 16
RIVALS_PER_TICK = 4
RESERVED_KINDS = frozenset({"start", "end"})  # the monitor's own records: no Event may pose as one
SERVICES = ("world", "hub", "router")  # whose tokens it follows: their leaves and returns are events


@dataclass(frozen=True, slots=True)
class Record:
    """One line of the run's log."""

    fields: dict[str, Any]

    def encode(self) -> bytes:
        return (json.dumps(self.fields, separators=(",", ":")) + "\n").encode()


@dataclass(frozen=True, slots=True)
class Sums:
    """Where the logged sequence stands: the last tick and its running sums."""

    t: int
    covered_sum: int
    engaged_sum: int


ORIGIN = Sums(-1, 0, 0)  # before tick 0


@dataclass
class Resume:
    """What a restarted monitor takes over from the log it appends to."""

    last: Sums
    logged: int = 0  # tick records in the run's log
    late_ticks: int = 0
    gaps: list[tuple[int, int]] = field(default_factory=list)  # unfilled
    sums: dict[int, tuple[int, int]] = field(default_factory=dict)  # recent t -> (covered_sum, engaged_sum)


def read_resume(lines: Iterable[str], swarm: str, params: Params) -> Resume | None:
    """Where the log's last run stands, if it is this swarm's and these
    parameters' run and has not ended; None: start a new run's log."""
    run: Resume | None = None
    want = params.to_dict()
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line torn by a kill
        if not isinstance(rec, dict):
            continue
        event = rec.get("event")
        if event == "start":
            run = Resume(ORIGIN) if rec.get("swarm") == swarm and rec.get("params") == want else None
        elif run is None:
            continue
        elif event == "end":
            run = None
        elif event == "gap" and isinstance(rec.get("detail"), dict) and rec["detail"].get("filled") is False:
            run.gaps.append((int(rec["detail"]["from"]), int(rec["detail"]["to"])))
        elif event is None and isinstance(rec.get("t"), int):
            t = rec["t"]
            steps = t + 1  # the sums behind xi and theta, recovered exactly (they are small integers)
            run.last = Sums(t, round(rec["xi"] * steps * params.n_targets),
                            round(rec["theta"] * steps * params.n_agents))  # fmt: skip
            run.sums[t] = (run.last.covered_sum, run.last.engaged_sum)
            if len(run.sums) > KEEP_SUMS:
                run.sums.pop(next(iter(run.sums)))
            run.logged += 1
            run.late_ticks += 1 if rec.get("late") else 0
    return run


class Untrusted(Exception):
    """A Tick the monitor does not log; `reason` names the counter."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class TickChain:
    """The rules of which Tick may be logged next (the module's header)."""

    def __init__(self, params: Params, last: Sums) -> None:
        self.params = params
        self.last = last

    def possible(self, tick: wire.Tick) -> None:
        """Numbers no world can send, whatever came before."""
        p = self.params
        t, steps = tick.t, tick.steps
        if steps != t + 1:
            raise Untrusted("impossible", f"tick {t} claims {steps} steps, not {t + 1}")
        if not 0 <= tick.covered_sum <= steps * p.n_targets:
            raise Untrusted("impossible", f"tick {t}: covered_sum {tick.covered_sum} makes Xi outside [0, 1]")
        if not 0 <= tick.engaged_sum <= steps * p.n_agents:
            raise Untrusted(
                "impossible", f"tick {t}: engaged_sum {tick.engaged_sum} makes Theta outside [0, 1]"
            )
        if tick.engaged != sum(tick.s):
            raise Untrusted("impossible", f"tick {t}: engaged {tick.engaged} is not the {sum(tick.s)} S set")
        if len(set(tick.ids)) != len(tick.ids) or not set(tick.late) <= set(tick.ids):
            raise Untrusted("impossible", f"tick {t}: repeated ids or late ids outside the roster")
        if not tick.duration >= 0.0:
            raise Untrusted("impossible", f"tick {t}: duration {tick.duration} s")
        if t >= p.steps or tick.final != (t == p.steps - 1):
            raise Untrusted("impossible", f"tick {t} (final={tick.final}) in a run of {p.steps} ticks")

    def follows(self, tick: wire.Tick, across_gap: bool = False) -> None:
        """`tick` continues the logged sequence: the next tick with sums that
        add up, or (`across_gap`) any later one with sums that could."""
        self.possible(tick)
        last, covered = self.last, sum(tick.covered)
        dc, de = tick.covered_sum - last.covered_sum, tick.engaged_sum - last.engaged_sum
        if tick.t == last.t + 1:
            if dc != covered or de != tick.engaged:
                raise Untrusted(
                    "inconsistent", f"tick {tick.t}'s running sums do not add up from tick {last.t}"
                )
            return
        if not across_gap:
            raise Untrusted("ahead", f"tick {tick.t} is not the next after {last.t}")
        d = tick.t - last.t - 1  # ticks missing in between
        p = self.params
        if not (
            covered <= dc <= covered + d * p.n_targets and tick.engaged <= de <= tick.engaged + d * p.n_agents
        ):
            raise Untrusted("inconsistent", f"tick {tick.t}'s running sums cannot follow tick {last.t}'s")

    def advance(self, tick: wire.Tick) -> None:
        self.last = Sums(tick.t, tick.covered_sum, tick.engaged_sum)


class MonitorLogic:
    def __init__(self, params: Params, keys: wire.Keys, now: float, *, positions: bool = False,
                 keep_going: bool = False, status_period: float | None = None,
                 resume: Resume | None = None, stall: float | None = None,
                 verifier: Verifier | None = None) -> None:  # fmt: skip
        """`stall`: seconds between two calls of `on_time` that mean this
        process was stopped (its driver calls it at least every quarter of
        a second), logged as `monitor_stall`; None: never (a fake clock)."""
        self.params = params
        self.verifier = verifier  # the world's key: only ticks it signed are logged
        self.stall = stall
        self.turned = now  # the last on_time
        self.services: dict[str, float | None] = {}  # a service seen -> when its token went (None: up)
        self.keys = keys
        self.positions = positions
        self.keep_going = keep_going
        self.status_period = status_period  # None: no status line
        self.next_status = now
        self.clock_at = now  # monotonic time when...
        self.wall_offset = 0.0  # ...start() learns the wall time: wall = now + offset
        self.drops = wire.Drops()
        self.gate = EventGate(params.n_agents)  # per-source bounds on the Events logged (event_gate)
        self.refusals = SwarmRefusals(keys, self.drops, "monitor")
        self.world_drops: dict[str, int] = {}
        self.resume = resume
        r = resume or Resume(ORIGIN)
        self.chain = TickChain(params, r.last)
        self.late_ticks = r.late_ticks
        self.ticks = r.logged  # tick records in the log
        self.gaps: list[tuple[int, int]] = list(r.gaps)  # unfilled
        self.logged_sums = dict(r.sums)  # recent logged t -> (covered_sum, engaged_sum)
        self.untrusted: Counter[str] = Counter()
        self.untrusted_tokens = float(UNTRUSTED_BURST)
        self.untrusted_at = now
        self.untrusted_quiet = 0  # untrusted ticks not recorded as events since the last one
        self.pending: dict[int, list[tuple[wire.Tick, bool]]] = {}  # t -> (tick, from history)
        # t -> the sums of ticks of t that conflicted with the one logged but
        # follow a known tick too: heads the world's chain may go on from.
        self.rivals: dict[int, list[Sums]] = {}
        self.asking = False  # a history question is out
        self.history_deadline = math.inf
        self.attempt = 0  # of the question out or due again
        self.asked_last = -1  # the last tick it asks for
        self.retry_at = math.inf  # when a question nobody answered is asked again
        self.resume_ask: tuple[int, int] | None = None
        self.held: tuple[int, int] | None = None  # the range the world's history holds, once it answers
        self.filled: list[int] = []  # first and last tick filled from history, this question
        self.last: dict[str, Any] = {}
        self.final = False

    @property
    def done(self) -> bool:
        return self.final and not self.keep_going

    def wall(self, now: float) -> float:
        return now + self.wall_offset

    def start(self, swarm: str, wall_time: float) -> list[Out]:
        """The log's first record (or, resuming, the resume event and the
        question for the ticks missed); `wall_time`: seconds since the epoch."""
        self.wall_offset = wall_time - self.clock_at
        if self.resume is None:
            return [(RECORD, Record({"event": "start", "swarm": swarm, "params": self.params.to_dict(),
                                     "time": wall_time}))]  # fmt: skip
        first = self.chain.last.t + 1
        out: list[Out] = [
            self._event(self.clock_at, "monitor_resume", first, "monitor", {"from_tick": first})
        ]
        if first >= self.params.steps:  # the log holds the final tick: only its end was lost
            self._end(self.chain.last, self.clock_at, out)
            return out
        self.resume_ask = (first, self.params.steps - 1)  # asked at the first on_time: subscribed by then
        return out

    def dropped(self) -> dict[str, dict[str, int]]:
        return self.refusals.by_process(self.world_drops)

    # ------------------------------------------------------------ events
    def _event(self, now: float, kind: str, t: int, subject: str, detail: dict[str, Any],
               source: str = "monitor") -> Out:  # fmt: skip
        return (RECORD, Record({"event": kind, "t": t if t >= 0 else None, "wall": self.wall(now),
                                "source": source, "subject": subject, "detail": detail}))  # fmt: skip

    def on_event(self, key: str, raw: bytes, now: float) -> list[Out]:
        """Log an Event of the runtime as it comes."""
        if self.done:
            return NOTHING
        try:
            source = self.keys.event_source(key)
            if source == "monitor":
                raise wire.WireError("id", "an Event on the monitor's key: the monitor publishes none")
            if not self.gate.source_known(source):
                raise wire.WireError(
                    "id", f"an Event of {source}: the swarm's agents are 0..{self.params.n_agents - 1}"
                )
            if len(raw) > EVENT_BYTES:  # refused unread: counted by the gate, in its summary
                self.gate.admit(source, len(raw), now)
                return self._gate_summary(now)
            ev = wire.decode_event(raw, source)
            if ev.kind in RESERVED_KINDS:
                raise wire.WireError(
                    "kind", f"an Event of kind {ev.kind!r} would pose as the monitor's own record"
                )
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        if not self.gate.admit(source, len(raw), now):
            return self._gate_summary(now)
        fields = {"event": ev.kind, "t": ev.t if ev.t >= 0 else None, "wall": ev.wall, "source": ev.source,
                  "subject": ev.subject, "detail": ev.detail}  # fmt: skip
        return [(RECORD, Record(fields))]

    def _gate_summary(self, now: float, final: bool = False) -> list[Out]:
        """The `events_dropped` event of what the gate refused since its last, when due (or `final`)."""
        due = self.gate.due()
        if due is None or (now < due and not final):
            return NOTHING
        detail = self.gate.summary(now)
        assert detail is not None
        return [self._event(now, "events_dropped", self.chain.last.t + 1, "events", detail)]

    def _untrusted(self, err: Untrusted, t: int, now: float, kind: str = "untrusted_tick") -> list[Out]:
        """Count a refused tick; record it as an event (`kind`) unless too many came lately."""
        self.drops.add(wire.WireError(err.reason, str(err)))
        self.untrusted[err.reason] += 1
        if err.reason == "repeat":
            return NOTHING
        self.untrusted_tokens = min(
            UNTRUSTED_BURST, self.untrusted_tokens + (now - self.untrusted_at) / UNTRUSTED_PERIOD
        )
        self.untrusted_at = now
        if self.untrusted_tokens < 1.0:
            self.untrusted_quiet += 1
            return NOTHING
        self.untrusted_tokens -= 1.0
        detail: dict[str, Any] = {"reason": err.reason, "tick": t, "why": str(err)[:200]}
        if self.untrusted_quiet:
            detail["unrecorded"] = self.untrusted_quiet  # refused since the last event, without one
            self.untrusted_quiet = 0
        return [self._event(now, kind, t, "world", detail)]

    def on_service(self, key: str, present: bool, now: float) -> list[Out]:
        """The world's, the hub's or the router's token: a leave (a kill, or a
        freeze or cut past its lease) and a return are events, as an agent's are."""
        name = key.rsplit("/", 2)[-2]
        if self.done or name not in SERVICES:
            return NOTHING
        t = self.chain.last.t + 1  # noticed at the tick to come
        known, gone = name in self.services, self.services.get(name)
        if present:
            self.services[name] = None
            if not known or gone is None:
                return NOTHING  # seen for the first time, or up already (a repeated token)
            return [self._event(now, "service_join", t, name, {"down_s": round(now - gone, 3)})]
        if not known or gone is not None:
            return NOTHING  # never seen up, or gone already
        self.services[name] = now
        return [self._event(now, "service_leave", t, name, {})]

    # ------------------------------------------------------------- ticks
    def on_tick(self, key: str, raw: bytes, now: float) -> list[Out]:
        """A live Tick: log it (and what it lets follow) if it continues the sequence."""
        return self._take(raw, now, filled=False)

    def on_history(self, key: str, raw: bytes, now: float) -> list[Out]:
        """One reply of the world's tick history to the question out."""
        if not self.asking or self.done:
            return NOTHING  # an answer too late: the gap is settled
        p = self.params
        try:
            history, ticks = wire.decode_history(raw, p.arena, p.n_agents, p.n_targets)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        self.held = (history.held_first, history.held_last)
        out: list[Out] = []
        for tick in ticks:
            out += self._take_tick(tick, now, filled=True)
        return out

    def on_history_done(self, now: float) -> list[Out]:
        """The world's history has answered all it will; settle what is still missing."""
        if not self.asking:
            return NOTHING
        self.asking = False
        self.history_deadline = math.inf
        if self.held is None and self.attempt + 1 < HISTORY_ATTEMPTS:
            self.retry_at = now + HISTORY_RETRY
            asked = f"{self.chain.last.t + 1}..{self.asked_last}"
            again = f"attempt {self.attempt + 2} of {HISTORY_ATTEMPTS}"
            note = f"the world's history did not answer for ticks {asked}: asking again ({again})"
            return [(LOG, Note(note))]
        return self._settle(now)

    def _take(self, raw: bytes, now: float, filled: bool) -> list[Out]:
        if self.done:
            return NOTHING
        p = self.params
        try:
            tick = wire.decode_tick(raw, p.arena, p.n_agents, p.n_targets)
        except wire.WireError as err:
            self.drops.add(err)
            return NOTHING
        return self._take_tick(tick, now, filled)

    def _take_tick(self, tick: wire.Tick, now: float, filled: bool) -> list[Out]:
        if self.done:
            return NOTHING
        if self.verifier is not None and not self.verifier.valid_tick(tick):
            why = "without the world's signature" if not tick.proof else "with a signature not the world's"
            return self._untrusted(Untrusted("signature", f"tick {tick.t} {why}"), tick.t, now)
        last = self.chain.last
        if tick.t <= last.t:
            if filled:
                return NOTHING  # logged live meanwhile
            return self._old(tick, now)
        if tick.t > last.t + 1:
            return self._hold(tick, filled, now)
        out: list[Out] = []
        try:
            self._follow(tick, now, out)
        except Untrusted as err:
            return self._untrusted(err, tick.t, now)
        self._log(tick, filled, now, out)
        self._drain(now, out)
        return out

    def _follow(self, tick: wire.Tick, now: float, out: list[Out]) -> None:
        """`tick` (of last + 1) continues the logged tick, or else a rival of
        it, which then becomes the chain's head (and the logged one a rival):
        a tick the monitor could not tell from the real one never stops the
        real ones that follow. Untrusted if it continues neither."""
        try:
            self.chain.follows(tick)
            return
        except Untrusted as err:
            refused = err
        head = self.chain.last
        for rival in self._known(head.t):
            if rival == head:
                continue
            try:
                TickChain(self.params, rival).follows(tick)
            except Untrusted:
                continue
            self.chain.last = rival
            why = f"tick {tick.t} follows the other tick {head.t}, not the one logged: logged, and followed"
            out += self._untrusted(Untrusted("conflict", why), tick.t, now, "tick_conflict")
            return
        raise refused

    def _old(self, tick: wire.Tick, now: float) -> list[Out]:
        """A tick at or before the last logged: a harmless repeat, a conflict
        (another tick of t that follows a known tick too: kept as a rival
        head, and recorded) or a replay."""
        t = tick.t
        seen = self.logged_sums.get(t)
        if seen == (tick.covered_sum, tick.engaged_sum):
            return self._untrusted(Untrusted("repeat", f"tick {t} again, as logged"), t, now)
        if t >= self.chain.last.t - RIVAL_TICKS and self._continues_known(tick):
            rivals = self.rivals.setdefault(t, [])
            sums = Sums(t, tick.covered_sum, tick.engaged_sum)
            if sums not in rivals:
                rivals.append(sums)
                del rivals[:-RIVALS_PER_TICK]
            why = (f"tick {t} again, unlike the one logged, but following a known tick too: the world's or a "
                   "forger's; both kept")  # fmt: skip
            return self._untrusted(Untrusted("conflict", why), t, now, "tick_conflict")
        why = f"tick {t} again, unlike the one logged (last logged {self.chain.last.t})"
        return self._untrusted(Untrusted("replay", why), t, now)

    def _continues_known(self, tick: wire.Tick) -> bool:
        """Whether `tick` follows a known tick of t - 1: the one logged or a rival of it."""
        for head in [ORIGIN] if tick.t == 0 else self._known(tick.t - 1):
            try:
                TickChain(self.params, head).follows(tick)
            except Untrusted:
                continue
            return True
        return False

    def _known(self, t: int) -> list[Sums]:
        """The ticks of t the world's chain may go on from: the one logged, and its rivals."""
        logged = self.logged_sums.get(t)
        return ([Sums(t, *logged)] if logged is not None else []) + self.rivals.get(t, [])

    def _hold(self, tick: wire.Tick, filled: bool, now: float) -> list[Out]:
        """A tick ahead of the sequence: keep it, and ask the world for those in between."""
        try:
            self.chain.possible(tick)
        except Untrusted as err:
            return self._untrusted(err, tick.t, now)
        out: list[Out] = []
        if sum(map(len, self.pending.values())) >= MAX_PENDING:
            # Full: the farthest ahead goes, unless it is this one. The world's
            # own next ticks are the nearest, so ticks forged far ahead can
            # never keep them out.
            far = max(self.pending)
            if far <= tick.t:
                return self._untrusted(Untrusted("ahead", f"tick {tick.t}: too many ticks held ahead"),
                                       tick.t, now)  # fmt: skip
            for gone, _ in self.pending.pop(far):
                out += self._untrusted(Untrusted("ahead", f"tick {gone.t}: too many ticks held ahead"),
                                       gone.t, now)  # fmt: skip
        held = self.pending.setdefault(tick.t, [])
        if len(held) >= 2:
            # Two held already for this t: the newest replaces the older of
            # them (a live stream keeps coming; a forger's burst ends).
            gone, _ = held.pop(0)
            out += self._untrusted(Untrusted("ahead", f"tick {gone.t}: a third tick of it held ahead"),
                                   gone.t, now)  # fmt: skip
        held.append((tick, filled))
        if self.asking or self.retry_at < math.inf:
            return out
        return out + self._ask(self.chain.last.t + 1, tick.t - 1, now)

    def _ask(self, first: int, last: int, now: float, attempt: int = 0) -> list[Out]:
        self.asking, self.held, self.filled = True, None, []
        self.attempt, self.asked_last, self.retry_at = attempt, last, math.inf
        self.history_deadline = now + HISTORY_TIMEOUT
        return [(HISTORY, wire.HistoryQuery(first, last))]

    def _ask_again(self, now: float) -> list[Out]:
        """The question nobody answered, for what is still missing."""
        self.retry_at = math.inf
        first = self.chain.last.t + 1
        last = min(self.pending) - 1 if self.pending else self.asked_last
        if last < first:
            return self._settle(now)  # live ticks have closed what it asked for
        return self._ask(first, last, now, self.attempt + 1)

    def _settle(self, now: float) -> list[Out]:
        """After the history question: what is still missing before the ticks
        held is a gap, recorded, and the tick that may follow it is logged.

        The world keeps its newest ticks and says which (`held`), so when it
        answered, the gap ends just before the oldest tick it holds, and that
        tick follows it; anything held before that tick is no world's. When
        it did not answer or holds nothing (no history, a restarted world, or
        too late), the first held tick that the next one held continues may
        follow the gap, unless it is final: a stream of live ticks, not a
        lone message."""
        out: list[Out] = []
        self._filled_event(now, out)
        oldest = self.held[0] if self.held is not None and self.held[0] >= 0 else None
        last = self.chain.last.t
        if oldest is not None and oldest <= last + 1:
            return out  # the answer reached the sequence: nothing is missing
        for t in sorted(self.pending):
            if oldest is not None and t < oldest:
                for _ in self.pending.pop(t):
                    out += self._untrusted(
                        Untrusted("ahead", f"tick {t} is before the world's oldest, {oldest}"), t, now
                    )
                continue
            if oldest is not None and t > oldest:
                break
            for tick, filled in list(self.pending[t]):
                try:
                    if oldest is None:
                        if tick.final:
                            raise Untrusted("final_after_gap", f"final tick {t} after ticks nobody gave")
                        self.chain.follows(tick, across_gap=True)
                        if not self._continued(tick):
                            continue  # no live stream behind it yet: it waits
                    else:
                        self.chain.follows(tick, across_gap=True)
                except Untrusted as err:
                    self.pending[t].remove((tick, filled))
                    out += self._untrusted(err, t, now)
                    continue
                del self.pending[t]
                gap = (last + 1, t - 1)
                self.gaps.append(gap)
                out.append(self._event(now, "gap", gap[0], "monitor",
                                       {"from": gap[0], "to": gap[1], "filled": False}))  # fmt: skip
                self._log(tick, filled, now, out)
                self._drain(now, out)
                self._filled_event(now, out)
                return out
            if not self.pending[t]:
                del self.pending[t]
            if oldest is not None:
                break
        return out

    def _continued(self, tick: wire.Tick) -> bool:
        """Whether a held tick of t + 1 continues `tick`."""
        chain = TickChain(self.params, Sums(tick.t, tick.covered_sum, tick.engaged_sum))
        for after, _ in self.pending.get(tick.t + 1, []):
            try:
                chain.follows(after)
            except Untrusted:
                continue
            return True
        return False

    def _drain(self, now: float, out: list[Out]) -> None:
        """Log the held ticks that now continue the sequence."""
        while self.pending and not self.done:
            first_t = min(self.pending)
            if first_t > self.chain.last.t + 1:
                return
            for tick, filled in self.pending.pop(first_t):
                if tick.t <= self.chain.last.t:  # another tick for this t was logged first
                    out += self._old(tick, now)
                    continue
                try:
                    self._follow(tick, now, out)
                except Untrusted as err:
                    out += self._untrusted(err, tick.t, now)
                    continue
                self._log(tick, filled, now, out)

    def _filled_event(self, now: float, out: list[Out]) -> None:
        if self.filled:
            a, b = self.filled[0], self.filled[-1]
            out.append(self._event(now, "gap", a, "monitor", {"from": a, "to": b, "filled": True}))
            self.filled = []

    def _log(self, tick: wire.Tick, filled: bool, now: float, out: list[Out]) -> None:
        p = self.params
        self.chain.advance(tick)
        self.logged_sums[tick.t] = (tick.covered_sum, tick.engaged_sum)
        if self.rivals and min(self.rivals) < tick.t - RIVAL_TICKS:
            self.rivals = {t: r for t, r in self.rivals.items() if t >= tick.t - RIVAL_TICKS}
        if len(self.logged_sums) > KEEP_SUMS:
            self.logged_sums.pop(next(iter(self.logged_sums)))
        if filled:
            self.filled = [self.filled[0] if self.filled else tick.t, tick.t]
        self.world_drops = tick.dropped
        self.ticks += 1
        if tick.late:
            self.late_ticks += 1
        steps = tick.steps
        record: dict[str, Any] = {
            "t": tick.t,
            "wall": self.wall(now),
            "coverage": [int(c) for c in tick.covered],
            "xi": tick.covered_sum / (steps * p.n_targets),
            "theta": tick.engaged_sum / (steps * p.n_agents),
            "alive": len(tick.ids),
            "engaged": tick.engaged,
            "duration_ms": round(tick.duration * 1e3, 3),
            "late": list(tick.late),
            "mode": "lockstep" if tick.lockstep else "real-time",
        }
        if filled:
            record["filled"] = True
        dropped = self.dropped()
        if dropped:
            record["dropped"] = dropped
        if self.positions:
            record["ids"] = list(tick.ids)
            record["x"] = [[tick.x[2 * q], tick.x[2 * q + 1]] for q in range(len(tick.ids))]
        self.last = record
        out.append((RECORD, Record(record)))
        if tick.final:
            self._end(self.chain.last, now, out)

    def _end(self, last: Sums, now: float, out: list[Out]) -> None:
        """The end record, after the final tick."""
        p, steps = self.params, last.t + 1
        self.final = True
        self._filled_event(now, out)
        self.asking, self.history_deadline, self.retry_at, self.pending = False, math.inf, math.inf, {}
        out += self._gate_summary(now, final=True)
        out.append((RECORD, Record({
            "event": "end", "ticks": steps, "xi": last.covered_sum / (steps * p.n_targets),
            "theta": last.engaged_sum / (steps * p.n_agents),
            "late_ticks": self.late_ticks, "late_pct": 100.0 * self.late_ticks / max(self.ticks, 1),
            "dropped": self.dropped(), "logged": self.ticks, "gaps": [list(g) for g in self.gaps],
            "missing": sum(b - a + 1 for a, b in self.gaps), "untrusted": dict(self.untrusted),
            "events_dropped": self.gate.totals(),
        })))  # fmt: skip
        # On the wire too: a world that waits for a monitor at its end is done.
        detail: dict[str, int | float | str | bool] = {"ticks": steps, "logged": self.ticks}
        out.append(
            (
                self.keys.event("monitor"),
                wire.Event(last.t, self.wall(now), "monitor", "log_end", "monitor", detail),
            )
        )
        if self.status_period is not None:
            out.append((STATUS, Note(self.status())))

    def on_stats(self, key: str, raw: bytes, now: float) -> list[Out]:
        self.refusals.on_stats(key, raw)
        return NOTHING

    # ------------------------------------------------------------- clock
    def wake_at(self) -> float:
        if self.done:
            return -math.inf
        if self.resume_ask is not None:
            return -math.inf
        status = self.next_status if self.status_period is not None else math.inf
        summary = self.gate.due()
        return min(status, self.history_deadline, self.retry_at, math.inf if summary is None else summary)

    def on_time(self, now: float) -> list[Out]:
        if self.done:
            return NOTHING
        out: list[Out] = []
        if self.stall is not None and now - self.turned >= self.stall:  # stopped (SIGSTOP), now going again
            stalled = {"seconds": round(now - self.turned, 3)}
            out.append(self._event(now, "monitor_stall", self.chain.last.t + 1, "monitor", stalled))
        self.turned = now
        out += self._gate_summary(now)
        if self.resume_ask is not None:
            first, last = self.resume_ask
            self.resume_ask = None
            if not self.asking and first > self.chain.last.t:
                out += self._ask(first, last, now)
        if now >= self.history_deadline:  # the world's history did not answer in time
            self.asking = False
            self.history_deadline = math.inf
            out += self._settle(now)
        if now >= self.retry_at:
            out += self._ask_again(now)
        if self.status_period is not None and now >= self.next_status:
            self.next_status = now + self.status_period
            out.append((STATUS, Note(self.status())))
        return out

    def status(self) -> str:
        r = self.last
        if not r:
            return "waiting for the world..."
        refused = sum(sum(c.values()) for c in self.dropped().values())
        return (
            f"t={r['t']:>7}  alive={r['alive']:>4}  xi={r['xi']:.4f}  theta={r['theta']:.4f}  "
            f"tick={r['duration_ms']:7.2f} ms  late ticks={self.late_ticks}  refused={refused}"
        )
