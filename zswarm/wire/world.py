"""What the world publishes besides Obs: the Roster of each tick for the
hub, the Tick record for the monitor, and the history of Ticks it answers
queries from."""

from __future__ import annotations

import operator
from dataclasses import dataclass, replace

import msgpack

from zswarm.wire.codec import (
    HISTORY,
    HISTORY_QUERY,
    ROSTER,
    TICK,
    VERSION,
    WireError,
    _bool,
    _counters,
    _ids,
    _inside,
    _int,
    _num,
    _pack,
    _tick,
    _unpack,
)


@dataclass(frozen=True, slots=True)
class Roster:
    """The world's opening of tick t, for the hub: whose states to gather.

    ids: the agents sent Obs(t); lockstep: as in their Obs; wait: seconds the
    hub may wait for their states before it publishes Bundle(t).
    """

    t: int
    ids: tuple[int, ...]
    lockstep: bool
    wait: float

    def encode(self) -> bytes:
        return _pack([VERSION, ROSTER, self.t, list(self.ids), self.lockstep, self.wait])


def decode_roster(raw: bytes, n_agents: int) -> Roster:
    m = _unpack(raw, ROSTER, 4, "Roster")
    t = _tick(m[2])
    ids = _ids(m[3], n_agents, "roster")
    wait = _num(m[5], "wait")
    if not 0.0 <= wait <= 60.0:
        raise WireError("time", f"wait={wait} is not in [0, 60] s")
    return Roster(t, ids, _bool(m[4], "lockstep"), wait)


@dataclass(frozen=True, slots=True)
class Tick:
    """The world's facts of tick t, for the monitor.

    ids/x/s: the agents live at t, their poses x[t] (flattened pairs) and the
    S they reported; y: targets' positions after their move (flattened);
    covered: cov(m, t); engaged: sum of S; covered_sum/engaged_sum/steps: the
    running sums behind Xi and Theta; late: ids whose command for t was
    missing when the tick closed; duration: seconds the tick took; dropped:
    the world's refused-message counters; final: the run's last tick;
    proof: with a signing key, the world's Ed25519 signature of the rest
    (`zswarm.security.attest.tick_message`), b"" (not sent) otherwise.
    """

    t: int
    ids: tuple[int, ...]
    x: tuple[float, ...]
    s: tuple[bool, ...]
    y: tuple[float, ...]
    covered: tuple[bool, ...]
    engaged: int
    covered_sum: int
    engaged_sum: int
    steps: int
    late: tuple[int, ...]
    duration: float
    lockstep: bool
    final: bool
    dropped: dict[str, int]
    proof: bytes = b""

    def encode(self) -> bytes:
        fields = [VERSION, TICK, self.t, list(self.ids), list(self.x), list(self.s), list(self.y),
                  list(self.covered), self.engaged, self.covered_sum, self.engaged_sum, self.steps,
                  list(self.late), self.duration, self.lockstep, self.final, self.dropped]  # fmt: skip
        if self.proof:
            fields.append(self.proof)
        return _pack(fields)

    def unsigned(self) -> bytes:
        """The encoding of this tick without its signature: what the world signs."""
        return replace(self, proof=b"").encode() if self.proof else self.encode()


TICK_PROOF_BYTES = 64  # an Ed25519 signature


def decode_tick(raw: bytes, arena: float, n_agents: int, n_targets: int) -> Tick:
    m = _unpack(raw, TICK, 15, "Tick", optional=1)
    proof = b""
    if len(m) == 18:
        proof = m[17]
        if type(proof) is not bytes or len(proof) != TICK_PROOF_BYTES:
            raise WireError("shape", f"Tick signature is not {TICK_PROOF_BYTES} bytes")
    t = _tick(m[2])
    ids = _ids(m[3], n_agents, "ids")
    if type(m[4]) is not list or len(m[4]) != 2 * len(ids):
        raise WireError("shape", "Tick x is not one (x, y) pair per live agent")
    x = tuple(_num(c, "pose") for c in m[4])
    for q in range(len(ids)):
        _inside(x[2 * q], x[2 * q + 1], arena, "pose")
    if type(m[5]) is not list or len(m[5]) != len(ids):
        raise WireError("shape", "Tick s is not one state per live agent")
    s = tuple(_bool(b, "tracking") for b in m[5])
    if type(m[6]) is not list or len(m[6]) != 2 * n_targets:
        raise WireError("shape", "Tick y is not one (x, y) pair per target")
    y = tuple(_num(c, "target") for c in m[6])
    for q in range(n_targets):
        _inside(y[2 * q], y[2 * q + 1], arena, "target")
    if type(m[7]) is not list or len(m[7]) != n_targets:
        raise WireError("shape", "Tick covered is not one flag per target")
    covered = tuple(_bool(b, "covered") for b in m[7])
    late = _ids(m[12], n_agents, "late")
    return Tick(
        t, ids, x, s, y, covered, _int(m[8], "engaged"), _int(m[9], "covered_sum"),
        _int(m[10], "engaged_sum"), _int(m[11], "steps"), late, _num(m[13], "duration"),
        _bool(m[14], "lockstep"), _bool(m[15], "final"), _counters(m[16]), proof,
    )  # fmt: skip


# ------------------------------------------------------------ tick history

# A History reply holds encoded Ticks up to about this many bytes; a long
# range comes as several. Each reply must fit in one Zenoh batch (64 KiB):
# a reply that Zenoh has to fragment, sent from the queryable's thread of a
# process whose Zenoh runtime has one worker thread (`zconfig`), stalls that
# session for seconds (measured: a 140 KB reply never arrived in 3 s and the
# world lost its router session; 16-60 KB replies of the same 140 KB came in
# 0.14-0.16 s, with no stall), which is how a forged Tick far ahead, whose gap
# the monitor asks the world's history to fill, used to cut the world off.
HISTORY_REPLY_BYTES = 32 * 1024


@dataclass(frozen=True, slots=True)
class HistoryQuery:
    """A query, on the world's history key, for the Ticks first..last (inclusive)."""

    first: int
    last: int

    def encode(self) -> bytes:
        return _pack([VERSION, HISTORY_QUERY, self.first, self.last])


def decode_history_query(raw: bytes) -> HistoryQuery:
    m = _unpack(raw, HISTORY_QUERY, 2, "HistoryQuery")
    first, last = _tick(m[2], "first"), _tick(m[3], "last")
    if first > last:
        raise WireError("time", f"HistoryQuery first={first} is after last={last}")
    return HistoryQuery(first, last)


@dataclass(frozen=True, slots=True)
class History:
    """One reply to a HistoryQuery: some of the asked Ticks, ascending.

    held_first..held_last: the ticks the world holds now (both -1 when it
    holds none), so the asker knows which asked ticks are gone for good;
    ticks: each Tick encoded as on the tick key (the asker decodes each
    with `decode_tick`, so a forged one is refused like any Tick). Every
    reply of one query carries the same held range.
    """

    held_first: int
    held_last: int
    ticks: tuple[bytes, ...]

    def encode(self) -> bytes:
        return _pack([VERSION, HISTORY, self.held_first, self.held_last, list(self.ticks)])


def decode_history(raw: bytes, arena: float, n_agents: int, n_targets: int) -> tuple[History, list[Tick]]:
    """The reply and its Ticks, each validated; refused whole if any is wrong
    or the ticks are not ascending inside the held range."""
    m = _unpack(raw, HISTORY, 3, "History")
    first, last = _int(m[2], "held_first"), _int(m[3], "held_last")
    if not ((first == last == -1) or 0 <= first <= last < 2**62):
        raise WireError("time", f"History held range {first}..{last} is neither empty (-1..-1) nor ticks")
    if type(m[4]) is not list or not all(type(b) is bytes for b in m[4]):
        raise WireError("shape", "History ticks are not a list of encoded Ticks")
    ticks = [decode_tick(b, arena, n_agents, n_targets) for b in m[4]]
    ts = [tk.t for tk in ticks]
    if ts and (ts[0] < first or ts[-1] > last or not all(map(operator.lt, ts, ts[1:]))):
        raise WireError("time", f"History ticks are not ascending inside the held range {first}..{last}")
    return History(first, last, tuple(m[4])), ticks


def history_replies(held_first: int, held_last: int, ticks: list[bytes]) -> list[History]:
    """The replies carrying these encoded Ticks (ascending), each at most
    about HISTORY_REPLY_BYTES; always at least one, so that an asker of a
    range the world no longer holds learns what it holds."""
    replies: list[History] = []
    chunk: list[bytes] = []
    size = 0
    for raw in ticks:
        if chunk and size + len(raw) > HISTORY_REPLY_BYTES:
            replies.append(History(held_first, held_last, tuple(chunk)))
            chunk, size = [], 0
        chunk.append(raw)
        size += len(raw)
    if chunk or not replies:
        replies.append(History(held_first, held_last, tuple(chunk)))
    return replies


def tick_number(raw: bytes) -> int:
    """The t of an encoded Tick this process made, without decoding the rest."""
    unpacker = msgpack.Unpacker()
    unpacker.feed(raw)
    unpacker.read_array_header()
    unpacker.skip()
    unpacker.skip()
    t: int = unpacker.unpack()
    return t
