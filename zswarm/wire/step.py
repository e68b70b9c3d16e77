"""The messages of a tick's step: the world's Obs to an agent, the agents'
States, Cmds and (hardware mode) Poses, and the hub's Bundle of States.
Everything an agent process sends or reads every tick."""

from __future__ import annotations

import itertools
import math
import operator
import struct
from dataclasses import dataclass
from typing import Any

from zswarm.wire.codec import (
    BUNDLE,
    CMD,
    NONE_STAMP,
    OBS,
    POSE,
    STATE,
    VERSION,
    WireError,
    _bool,
    _check_id,
    _ids,
    _inside,
    _int,
    _num,
    _pack,
    _point,
    _stamp,
    _tick,
    _unpack,
    _unpack_fast,
)

# HOT_MESSAGES: Obs, State, Cmd and Bundle are built at every agent tick, so
# they are plain slotted dataclasses, not frozen ones: a frozen dataclass's
# `__init__` sets each field through `object.__setattr__`, five times the
# cost. Nothing changes a message once built; treat them as immutable.


@dataclass(slots=True)  # HOT_MESSAGES
class Obs:
    """What the world tells agent `id` at tick t: its pose and what it sees.

    targets: (target index, y0, y1) of the targets within rho of it only.
    roster: the agents whose State of tick t the world expects (its live set);
    joined: the agent (re)joins now and starts from the initial memory;
    lockstep: decide only on states of tick t, waiting for them at most
    `wait` seconds (real time: decide at once on the newest held; wait is 0).
    proofs: with attestation on, the world's signature of each target's
    sighting, one per target (`zswarm.security.attest`); empty otherwise,
    and then not sent.
    """

    t: int
    id: int
    x: tuple[float, float]
    targets: tuple[tuple[int, float, float], ...]
    roster: tuple[int, ...]
    joined: bool
    lockstep: bool
    wait: float
    proofs: tuple[bytes, ...] = ()

    def encode(self) -> bytes:
        fields: list[Any] = [VERSION, OBS, self.t, self.id, self.x[0], self.x[1],
                  self.targets, self.roster, self.joined, self.lockstep, self.wait]  # fmt: skip
        if self.proofs:
            fields.append(self.proofs)
        return _pack(fields)


PROOF_BYTES = 64  # an attestation: an Ed25519 signature


def _proofs(v: Any, n: int) -> tuple[bytes, ...]:
    if type(v) is not list or len(v) != n or not all(type(b) is bytes and len(b) == PROOF_BYTES for b in v):
        raise WireError("shape", f"Obs proofs are not one {PROOF_BYTES}-byte signature per target")
    return tuple(v)


_OBS_TYPES = (int, int, int, int, float, float, list, list, bool, bool, float)
_INT_ONLY = {int}


# Ids of a full roster, which the interpreter keeps as one shared object each
# (CPython's small integers, -5..256): a decoded id is then the very object.
_SMALL_IDS = list(range(257))


def _small_ids(roster: list[Any], n_agents: int) -> bool:
    """Whether the roster is 0, 1, ..., len - 1 (every agent of a run) and
    fits in [0, n_agents); False says only that the general check must decide.

    Compared by identity, so that neither True nor 1.0 passes for 1: one
    C-level pass where the type, min and max checks take three.
    """
    return len(roster) <= min(n_agents, len(_SMALL_IDS)) and all(map(operator.is_, roster, _SMALL_IDS))


def decode_obs(raw: bytes, key_id: int, arena: float, n_agents: int, n_targets: int) -> Obs:
    # Every agent decodes one a tick, right after it wakes, when every
    # distinct check costs cache misses: a fast path for the common, valid
    # message in one condition, as decode_state; anything it does not accept
    # goes through the checked path, which names what is wrong.
    m = _unpack_fast(raw)
    proofs: tuple[bytes, ...] = ()
    if type(m) is list and len(m) == 12:  # attested: the proofs are checked whole, then the rest
        try:
            proofs = _proofs(m.pop(), len(m[6]) if type(m[6]) is list else -1)
        except WireError:
            m = None
    if type(m) is list and len(m) == 11 and tuple(map(type, m)) == _OBS_TYPES:
        _, kind, t, i, x0, x1, seen, roster, joined, lockstep, wait = m
        if (
            m[0] == VERSION and kind == OBS and i == key_id and 0 <= i < n_agents and 0 <= t < 2**62
            and 0.0 <= x0 <= arena and 0.0 <= x1 <= arena and 0.0 <= wait <= 60.0
            and len(seen) <= n_targets
            and (not roster or _small_ids(roster, n_agents)
                 or (set(map(type, roster)) <= _INT_ONLY and min(roster) >= 0 and max(roster) < n_agents))
        ):  # fmt: skip
            targets = []
            for tp in seen:
                if not (type(tp) is list and len(tp) == 3):
                    break
                j, y0, y1 = tp
                if not (type(j) is int and 0 <= j < n_targets and type(y0) is float and type(y1) is float
                        and 0.0 <= y0 <= arena and 0.0 <= y1 <= arena):  # fmt: skip
                    break
                targets.append((j, y0, y1))
            else:
                return Obs(t, i, (x0, x1), tuple(targets), tuple(roster), joined, lockstep, wait, proofs)
    return _decode_obs_checked(raw, key_id, arena, n_agents, n_targets)


def _decode_obs_checked(raw: bytes, key_id: int, arena: float, n_agents: int, n_targets: int) -> Obs:
    m = _unpack(raw, OBS, 9, "Obs", optional=1)
    t = _tick(m[2])
    i = _check_id(_int(m[3], "id"), key_id, n_agents, "Obs")
    x = _point(m[4], m[5], arena, "pose")
    if type(m[6]) is not list or len(m[6]) > n_targets:
        raise WireError("shape", "Obs targets is not a list of at most J entries")
    targets = []
    for tp in m[6]:
        if type(tp) is not list or len(tp) != 3:
            raise WireError("shape", "an Obs target is not [index, y0, y1]")
        j = _int(tp[0], "target index")
        if not 0 <= j < n_targets:
            raise WireError("id", f"target index {j} is outside [0, {n_targets})")
        targets.append((j, *_point(tp[1], tp[2], arena, "target")))
    roster = _ids(m[7], n_agents, "roster")
    wait = _num(m[10], "wait")
    if not 0.0 <= wait <= 60.0:
        raise WireError("time", f"wait={wait} is not in [0, 60] s")
    proofs = _proofs(m[11], len(targets)) if len(m) == 12 else ()
    return Obs(t, i, x, tuple(targets), roster, _bool(m[8], "joined"), _bool(m[9], "lockstep"), wait, proofs)


@dataclass(slots=True)  # HOT_MESSAGES
class State:
    """What agent `id` tells every agent at tick t (after its own sighting).

    x: its pose; a_r: its repulsion strength; s: its tracking state S as left
    by tick t-1; own: its own sighting (p0, p1, stamp); offer: what it shares
    in step 5 (equal to own in share=own mode). Stamp NONE_STAMP = nothing.
    origin, proof: with attestation on, who sighted the offer and the world's
    signature of that sighting (`zswarm.security.attest`); -1 and b"" (not
    sent) when the offer is empty or unattested.
    """

    t: int
    id: int
    x: tuple[float, float]
    a_r: float
    s: bool
    own: tuple[float, float, int]
    offer: tuple[float, float, int]
    origin: int = -1
    proof: bytes = b""

    def encode(self) -> bytes:
        own, offer = self.own, self.offer
        fields: list[Any] = [VERSION, STATE, self.t, self.id, self.x[0], self.x[1], self.a_r, self.s,
                  own[0], own[1], own[2], offer[0], offer[1], offer[2]]  # fmt: skip
        if self.proof:
            fields += (self.origin, self.proof)
        return _pack(fields)


def _memory(p0: Any, p1: Any, stamp: Any, t: int, arena: float, what: str) -> tuple[float, float, int]:
    s = _stamp(stamp, t, f"{what} stamp")
    a, b = _num(p0, what), _num(p1, what)
    if s != NONE_STAMP:  # an empty slot's point is meaningless (zeros)
        _inside(a, b, arena, what)
    return a, b, s


_STATE_TYPES = (int, int, int, int, float, float, float, bool, float, float, int, float, float, int)
_isfinite = math.isfinite


def decode_state(raw: bytes, key_id: int, arena: float, n_agents: int) -> State:
    # Every agent decodes N states a tick: a fast path for the common, valid
    # message; anything it does not accept goes through the checked path,
    # which names what is wrong (or accepts, say, an integer coordinate).
    m = _unpack_fast(raw)
    origin, proof = -1, b""
    if type(m) is list and len(m) == 16:  # attested: origin and proof, then the rest as usual
        proof, origin = m.pop(), m.pop()
        if not (type(proof) is bytes and len(proof) == PROOF_BYTES and type(origin) is int
                and 0 <= origin < n_agents and m[13] != NONE_STAMP):  # fmt: skip
            m = None
    if type(m) is list and len(m) == 14 and tuple(map(type, m)) == _STATE_TYPES:
        _, kind, t, i, x0, x1, a_r, s, o0, o1, ot, f0, f1, ft = m
        if (
            m[0] == VERSION and kind == STATE and i == key_id and 0 <= i < n_agents and 0 <= t < 2**62
            and 0.0 <= x0 <= arena and 0.0 <= x1 <= arena and _isfinite(a_r)
            and ((0.0 <= o0 <= arena and 0.0 <= o1 <= arena and 0 <= ot <= t)
                 or (ot == NONE_STAMP and _isfinite(o0) and _isfinite(o1)))
            and ((0.0 <= f0 <= arena and 0.0 <= f1 <= arena and 0 <= ft <= t)
                 or (ft == NONE_STAMP and _isfinite(f0) and _isfinite(f1)))
        ):  # fmt: skip
            return State(t, i, (x0, x1), a_r, s, (o0, o1, ot), (f0, f1, ft), origin, proof)
    return _decode_state_checked(raw, key_id, arena, n_agents)


def _decode_state_checked(raw: bytes, key_id: int, arena: float, n_agents: int) -> State:
    m = _unpack(raw, STATE, 12, "State", optional=2)
    t = _tick(m[2])
    i = _check_id(_int(m[3], "id"), key_id, n_agents, "State")
    x = _point(m[4], m[5], arena, "pose")
    a_r = _num(m[6], "a_r")
    own = _memory(m[8], m[9], m[10], t, arena, "own sighting")
    offer = _memory(m[11], m[12], m[13], t, arena, "shared memory")
    if len(m) == 16:
        origin, proof = _int(m[14], "origin"), m[15]
        if not 0 <= origin < n_agents:
            raise WireError("id", f"State origin {origin} is outside [0, {n_agents})")
        if type(proof) is not bytes or len(proof) != PROOF_BYTES or offer[2] == NONE_STAMP:
            raise WireError("shape", f"State proof is not a {PROOF_BYTES}-byte signature of its offer")
        return State(t, i, x, a_r, _bool(m[7], "tracking"), own, offer, origin, proof)
    return State(t, i, x, a_r, _bool(m[7], "tracking"), own, offer)


@dataclass(slots=True)  # HOT_MESSAGES
class Cmd:
    """Agent `id`'s velocity command for tick t, and the S it reported in State(t)."""

    t: int
    id: int
    v: tuple[float, float]
    s: bool

    def encode(self) -> bytes:
        return _pack([VERSION, CMD, self.t, self.id, self.v[0], self.v[1], self.s])


_CMD_TYPES = (int, int, int, int, float, float, bool)


def decode_cmd(raw: bytes, key_id: int, n_agents: int) -> Cmd:
    # The world decodes N a tick, on the tick's critical path: a fast path for
    # the common, valid message, as decode_state.
    m = _unpack_fast(raw)
    if type(m) is list and len(m) == 7 and tuple(map(type, m)) == _CMD_TYPES:
        _, kind, t, i, v0, v1, s = m
        if (
            m[0] == VERSION and kind == CMD and i == key_id and 0 <= i < n_agents and 0 <= t < 2**62
            and _isfinite(v0) and _isfinite(v1)
        ):  # fmt: skip
            return Cmd(t, i, (v0, v1), s)
    return _decode_cmd_checked(raw, key_id, n_agents)


def _decode_cmd_checked(raw: bytes, key_id: int, n_agents: int) -> Cmd:
    m = _unpack(raw, CMD, 5, "Cmd")
    t = _tick(m[2])
    i = _check_id(_int(m[3], "id"), key_id, n_agents, "Cmd")
    v = (_num(m[4], "velocity"), _num(m[5], "velocity"))
    return Cmd(t, i, v, _bool(m[6], "tracking"))


@dataclass(slots=True)  # HOT_MESSAGES
class Pose:
    """Agent `id`'s report in hardware mode: its body's pose for tick t.

    x, heading: its body's localisation, the pose it takes part in tick t
    with; v: the velocity it last commanded its body, and s the S it
    reported in State(t - 1) (both for the decision of tick t - 1: zero and
    False before its first); stopped: a safety rule holds its body stopped.
    Sent after each decision (it closes tick t - 1 for the world) and,
    while the agent waits for a tick, about every `agent_logic.POSE_PERIOD`
    seconds.
    """

    t: int
    id: int
    x: tuple[float, float]
    heading: float
    v: tuple[float, float]
    s: bool
    stopped: bool

    def encode(self) -> bytes:
        return _pack(
            [VERSION, POSE, self.t, self.id, self.x[0], self.x[1], self.heading, self.v[0], self.v[1],
             self.s, self.stopped]
        )  # fmt: skip


def decode_pose(raw: bytes, key_id: int, arena: float, n_agents: int) -> Pose:
    m = _unpack(raw, POSE, 9, "Pose")
    t = _tick(m[2])
    i = _check_id(_int(m[3], "id"), key_id, n_agents, "Pose")
    x = _point(m[4], m[5], arena, "pose")
    heading = _num(m[6], "heading")
    v = (_num(m[7], "velocity"), _num(m[8], "velocity"))
    return Pose(t, i, x, heading, v, _bool(m[9], "tracking"), _bool(m[10], "stopped"))


# A Bundle's columns, little-endian: int64 (id, tick, offer stamp) and
# float64 (x0, x1, offer p0, offer p1) per row.
_BUNDLE_INTS, _BUNDLE_FLOATS = 3, 4
_bundle_structs: dict[int, tuple[struct.Struct, struct.Struct]] = {}


def _bundle_struct(n: int) -> tuple[struct.Struct, struct.Struct]:
    """The two column layouts of an n-row Bundle (a handful of n per process)."""
    got = _bundle_structs.get(n)
    if got is None:
        if len(_bundle_structs) >= 64:
            _bundle_structs.clear()
        got = _bundle_structs[n] = (
            struct.Struct(f"<{_BUNDLE_INTS * n}q"),
            struct.Struct(f"<{_BUNDLE_FLOATS * n}d"),
        )
    return got


@dataclass(slots=True)  # HOT_MESSAGES
class Bundle:
    """The hub's republication, at tick t, of the states it gathered.

    One row per agent, ascending ids, with what another agent's decision
    reads of its State (steps 4-5): its pose and the memory it offers
    (`ticks` holds each State's own t: t itself in lockstep, the newest one
    in real time). `rows` is flat, four numbers per row: x0, x1, offer p0,
    offer p1; an empty slot's point means nothing and is sent as (0, 0).
    The rest of a State (a_r, S, own sighting) is only ever used by the agent
    itself, so the hub leaves it out: less to send and to check.

    With attestation on (`zswarm.security.attest`), `origins` and `proofs`
    carry each row's State's origin and signature of its offer (-1 and b""
    for a row without one), sent as two more columns; empty otherwise.

    Why flat tuples: an agent decodes a bundle right after it wakes, when
    every object it builds and every distinct operation costs cache misses.
    Two `struct` unpacks give the columns, its one-agent step reads them by
    index, and nothing is copied or regrouped on the way.
    """

    t: int
    ids: tuple[int, ...]
    ticks: tuple[int, ...]
    rows: tuple[float, ...]
    offer_t: tuple[int, ...]
    origins: tuple[int, ...] = ()
    proofs: tuple[bytes, ...] = ()

    @classmethod
    def of(cls, t: int, states: list[State]) -> Bundle:
        """The bundle of these (already validated) states, sorted by id."""
        ordered = sorted(states, key=lambda st: st.id)
        rows: list[float] = []
        for st in ordered:
            rows += (*st.x, *st.offer[:2]) if st.offer[2] != NONE_STAMP else (*st.x, 0.0, 0.0)
        # The attestation columns are all or nothing: one per row when any row
        # is attested, none otherwise (`vouchers` and `encode` read them so).
        attested = any(st.proof for st in ordered)
        return cls(
            t, tuple(st.id for st in ordered), tuple(st.t for st in ordered), tuple(rows),
            tuple(st.offer[2] for st in ordered),
            tuple(st.origin for st in ordered) if attested else (),
            tuple(st.proof for st in ordered) if attested else (),
        )  # fmt: skip

    def vouchers(self) -> dict[int, tuple[int, bytes]]:
        """Each attested row's (origin, signature) by sender id.

        A bundle none of whose rows is attested carries no attestation
        columns at all (`of`, and the wire): it vouches for nobody, whatever
        the decision adopts from it (an unproven offer of an insider, say).
        """
        if not self.proofs:
            return {}
        return {i: (o, p) for i, o, p in zip(self.ids, self.origins, self.proofs, strict=True) if p}

    def __len__(self) -> int:
        return len(self.ids)

    def encode(self) -> bytes:
        n = len(self.ids)
        ints_layout, floats_layout = _bundle_struct(n)
        ints = [v for row in zip(self.ids, self.ticks, self.offer_t, strict=True) for v in row]
        fields = [VERSION, BUNDLE, self.t, n, ints_layout.pack(*ints), floats_layout.pack(*self.rows)]
        if self.proofs:
            blank = bytes(PROOF_BYTES)
            fields += [struct.pack(f"<{n}q", *self.origins), b"".join(p or blank for p in self.proofs)]
        return _pack(fields)


def decode_bundle(raw: bytes, arena: float, n_agents: int) -> Bundle:
    """A Bundle, refused whole if any row is wrong (the hub checked each State).

    Every agent decodes one a tick, so each check runs over whole columns in
    C (min, max, sum, map with `operator`), not row by row in Python.
    """
    m = _unpack(raw, BUNDLE, 4, "Bundle", optional=2)
    t = _tick(m[2])
    n = _int(m[3], "rows")
    if not 0 <= n <= n_agents:
        raise WireError("shape", f"Bundle of {n} rows for at most N = {n_agents} agents")
    ib, fb = m[4], m[5]
    ints_layout, floats_layout = _bundle_struct(n)
    if not (type(ib) is bytes and len(ib) == ints_layout.size and type(fb) is bytes
            and len(fb) == floats_layout.size):  # fmt: skip
        raise WireError("shape", f"Bundle columns are not {n} rows of the documented layout")
    ints, rows = ints_layout.unpack(ib), floats_layout.unpack(fb)
    ids, ticks, stamps = ints[0::3], ints[1::3], ints[2::3]
    # Each check has a shortcut for the common bundle (every agent, every row
    # of tick t), exact: where it does not hold the general check decides.
    if (
        n
        and ids != _ascending(n)
        and (ids[0] < 0 or ids[-1] >= n_agents or not all(map(operator.lt, ids, ids[1:])))
    ):
        raise WireError("id", f"Bundle ids are not ascending ids in [0, {n_agents})")
    of_t = ticks.count(t) == n
    if n and not of_t and (min(ticks) < 0 or max(ticks) > t):
        raise WireError("time", f"a Bundle row's tick is not in [0, t={t}]")
    total = sum(rows)
    if total - total != 0.0:  # NaN or infinity somewhere (or a sum beyond any arena)
        raise WireError("nonfinite", "a Bundle number is NaN or infinite")
    # Every number is a coordinate (empty slots hold (0, 0)), and all are finite.
    # A float64 below 0 has its sign bit set, the top bit of its last byte
    # (little-endian): with none set, no minimum needs computing.
    if n and ((not fb[7::8].isascii() and min(rows) < 0.0) or max(rows) > arena):
        raise WireError("arena", f"a Bundle pose or shared memory is outside the arena [0, {arena}]^2")
    # Each stamp is empty or a tick in [0, its row's tick] (with every row of
    # tick t, a check of the few distinct stamps says the same).
    if (
        not all(s == NONE_STAMP or 0 <= s <= t for s in set(stamps))
        if of_t
        else stamps.count(NONE_STAMP) + sum(map(operator.ge, stamps, itertools.repeat(0))) != n
        or any(map(operator.gt, stamps, ticks))
    ):
        raise WireError("time", "a Bundle shared-memory stamp is neither empty nor a tick in [0, its t]")
    if len(m) == 6:
        return Bundle(t, ids, ticks, rows, stamps)
    ob, pb = m[6], m[7]
    if not (type(ob) is bytes and len(ob) == 8 * n and type(pb) is bytes and len(pb) == PROOF_BYTES * n):
        raise WireError("shape", f"Bundle attestations are not {n} origins and {n} signatures")
    origins = struct.unpack(f"<{n}q", ob)
    # Origin -1: a row without a signature (its bytes mean nothing); else the
    # sighter of a signed offer, so a row with no offer has none.
    if any(o < -1 or o >= n_agents or (o >= 0 and stamps[q] == NONE_STAMP) for q, o in enumerate(origins)):
        raise WireError("shape", "a Bundle row's origin is not -1 or the agent id of a signed offer")
    proofs = tuple(
        b"" if o == -1 else pb[q * PROOF_BYTES : (q + 1) * PROOF_BYTES] for q, o in enumerate(origins)
    )
    return Bundle(t, ids, ticks, rows, stamps, origins, proofs)


_ascending_ids: dict[int, tuple[int, ...]] = {}


def _ascending(n: int) -> tuple[int, ...]:
    """(0, 1, ..., n - 1), the ids of a full bundle (a handful of n per process)."""
    got = _ascending_ids.get(n)
    if got is None:
        if len(_ascending_ids) >= 64:
            _ascending_ids.clear()
        got = _ascending_ids[n] = tuple(range(n))
    return got
