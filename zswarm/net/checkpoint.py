"""The world's checkpoint: everything it needs to resume a run where it stopped.

This module owns what a checkpoint holds, its file format and how it is
written and read. The world's logic returns a `Checkpoint` on the key
`CHECKPOINT` (not a network key) whenever a tick closes, before the next
tick's Obs, and its driver hands it to a `CheckpointFile`. The targets'
draws are counter based, so the tick is their whole stream position; agents
keep their own memory. docs/runtime.md, "Faults the runtime survives" (World
restart, The checkpoint file).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from zswarm.core.state import Targets
from zswarm.params import Params

FORMAT = "zswarm-world-checkpoint/2"
CHECKPOINT = "#checkpoint"  # the logic's output key for it: '#' is no key of the network


class CheckpointError(ValueError):
    """A checkpoint file that cannot be resumed from; the message says why."""


def fingerprint(params: Params, swarm: str) -> str:
    """What a checkpoint must match to be resumed: the swarm and every parameter."""
    return json.dumps({"swarm": swarm, "params": params.to_dict()}, sort_keys=True)


def mismatch(stored: object, params: Params, swarm: str) -> str:
    """Why a checkpoint's fingerprint is not this run's: its swarm, or the
    parameters that differ (at most five named)."""
    try:
        theirs = json.loads(stored) if isinstance(stored, str) else None
    except ValueError:
        theirs = None
    if type(theirs) is not dict or type(theirs.get("params")) is not dict:
        return "a checkpoint of another swarm or other parameters"
    if theirs.get("swarm") != swarm:
        return f"a checkpoint of swarm {theirs.get('swarm')!r}, not {swarm!r}"
    ours, other = params.to_dict(), theirs["params"]
    differ = sorted(name for name in ours.keys() | other.keys() if ours.get(name) != other.get(name))
    shown = ", ".join(f"{name}={other.get(name)!r} (now {ours.get(name)!r})" for name in differ[:5])
    more = f" and {len(differ) - 5} more" if len(differ) > 5 else ""
    return f"a checkpoint of other parameters: {shown}{more}"


def _array(a: np.ndarray[Any, Any]) -> list[Any]:
    return [a.dtype.str, list(a.shape), a.tobytes()]


def _unarray(v: Any, dtype: str, what: str) -> np.ndarray[Any, Any]:
    try:
        kind, shape, raw = v
        if kind != np.dtype(dtype).str:
            raise ValueError(f"dtype {kind}")
        return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint field {what} is not a {dtype} array ({exc})") from None


_TARGET_DTYPES = {"y": "<f8", "heading": "<f8", "waypoint": "<f8", "waypoint_age": "<i8",
                  "contacts": "<i8", "dash": "<i8"}  # fmt: skip


@dataclass(frozen=True, slots=True)
class Checkpoint:
    """The world after tick t - 1 closed, before tick t opens."""

    fingerprint: str
    t: int
    x: np.ndarray[Any, Any]  # (N, 2) the pose of every agent id
    targets: Targets
    covered_sum: int
    engaged_sum: int
    steps: int
    previous: tuple[int, ...]  # the roster of tick t - 1
    late_ticks: int
    late_cmds: int
    unsent_tick: bytes  # the encoded Tick of t - 1 if not published yet, else b""
    wall: float  # Unix time when tick t - 1 closed (NaN: unknown), to tell how long the world was down
    # Unix time the run's first tick opened (NaN: unknown), so that a resumed
    # world's summary times the whole run, not only its own part of it.
    started_wall: float = math.nan

    def encode(self) -> bytes:
        body = {
            "format": FORMAT, "fingerprint": self.fingerprint, "t": self.t, "x": _array(self.x),
            "targets": {f.name: _array(getattr(self.targets, f.name)) for f in fields(Targets)},
            "covered_sum": self.covered_sum, "engaged_sum": self.engaged_sum, "steps": self.steps,
            "previous": list(self.previous), "late_ticks": self.late_ticks, "late_cmds": self.late_cmds,
            "unsent_tick": self.unsent_tick, "wall": self.wall, "started_wall": self.started_wall,
        }  # fmt: skip
        out: bytes = msgpack.packb(body, use_bin_type=True)
        return out


def decode(raw: bytes, params: Params, swarm: str) -> Checkpoint:
    """The checkpoint in `raw`, if it is of this swarm and these parameters."""
    try:
        body = msgpack.unpackb(raw, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise CheckpointError(f"not a checkpoint ({type(exc).__name__})") from None
    if type(body) is not dict or body.get("format") != FORMAT:
        raise CheckpointError(f"not a checkpoint of format {FORMAT}")
    if body.get("fingerprint") != fingerprint(params, swarm):
        raise CheckpointError(mismatch(body.get("fingerprint"), params, swarm))
    try:
        n, j = params.n_agents, params.n_targets
        x = _unarray(body["x"], "<f8", "x")
        tg = body["targets"]
        targets = Targets(**{name: _unarray(tg[name], dt, name) for name, dt in _TARGET_DTYPES.items()})
        cp = Checkpoint(
            fingerprint=body["fingerprint"], t=int(body["t"]), x=x, targets=targets,
            covered_sum=int(body["covered_sum"]), engaged_sum=int(body["engaged_sum"]),
            steps=int(body["steps"]), previous=tuple(int(i) for i in body["previous"]),
            late_ticks=int(body["late_ticks"]), late_cmds=int(body["late_cmds"]),
            unsent_tick=bytes(body["unsent_tick"]), wall=float(body["wall"]),
            started_wall=float(body.get("started_wall", math.nan)),  # absent from older checkpoints
        )  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint field missing or malformed ({exc})") from None
    if x.shape != (n, 2) or targets.y.shape != (j, 2) or not 0 <= cp.t <= params.steps:
        raise CheckpointError("checkpoint arrays or tick do not fit the parameters")
    if any(not 0 <= i < n for i in cp.previous):
        raise CheckpointError("checkpoint roster holds an id outside [0, N)")
    return cp


# The file: a header, then two slots of SLOT bytes each (a multiple of
# ALIGN, so a slot's write touches only its own pages). A slot is a RECORD
# (sequence number, payload length, CRC-32 of those two and the payload),
# then the payload; all zeros is an empty slot.
MAGIC = b"zswcp2\x00\x00"
HEADER = struct.Struct("<8sQI")  # magic, slot size, CRC-32 of the two
RECORD = struct.Struct("<QII")  # sequence number, payload length, CRC-32
ALIGN = 4096


def _crc(seq: int, payload: bytes) -> int:
    return zlib.crc32(payload, zlib.crc32(struct.pack("<QI", seq, len(payload))))


def _header(slot: int) -> bytes:
    head = HEADER.pack(MAGIC, slot, 0)[:-4]
    return (head + struct.pack("<I", zlib.crc32(head))).ljust(ALIGN, b"\x00")


def _slot_size(length: int) -> int:
    """Room for a payload twice this long: a larger one later is rare."""
    need = RECORD.size + 2 * length
    return -(-need // ALIGN) * ALIGN


@dataclass(frozen=True, slots=True)
class Slots:
    """What a checkpoint file holds: its slot size and each slot's
    (sequence number, payload) when whole, else None, and whether the
    slots that are not whole are empty (never written)."""

    slot: int
    whole: tuple[tuple[int, bytes] | None, tuple[int, bytes] | None]
    torn: int  # slots neither whole nor empty

    def newest(self) -> tuple[int, int, bytes] | None:
        """(slot index, sequence number, payload) of the newest whole slot."""
        best = [(rec[0], i, rec[1]) for i, rec in enumerate(self.whole) if rec is not None]
        if not best:
            return None
        seq, i, payload = max(best)
        return i, seq, payload


def read_slots(raw: bytes, what: str) -> Slots:
    magic, slot, crc = HEADER.unpack_from(raw) if len(raw) >= HEADER.size else (b"", 0, 0)
    if magic != MAGIC or crc != zlib.crc32(raw[: HEADER.size - 4]) or slot < ALIGN or slot % ALIGN:
        raise CheckpointError(f"{what} is not a zswarm world checkpoint file")
    whole: list[tuple[int, bytes] | None] = []
    torn = 0
    for i in range(2):
        at = ALIGN + i * slot
        rec = raw[at : at + RECORD.size].ljust(RECORD.size, b"\x00")
        seq, length, crc = RECORD.unpack(rec)
        payload = raw[at + RECORD.size : at + RECORD.size + length]
        if seq > 0 and length <= slot - RECORD.size and len(payload) == length and crc == _crc(seq, payload):
            whole.append((seq, payload))
        else:
            whole.append(None)
            torn += rec != bytes(RECORD.size)
    return Slots(slot, (whole[0], whole[1]), torn)


def load(path: Path, params: Params, swarm: str) -> Checkpoint | None:
    """The newest whole checkpoint at `path`; None when there is no file, or
    none was ever written whole (the first write was cut short)."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    slots = read_slots(raw, str(path))
    newest = slots.newest()
    if newest is None:
        if slots.torn > 1:  # one write at a time tears at most one slot: something else wrote here
            raise CheckpointError(f"both slots of {path} are corrupt")
        return None
    return decode(newest[2], params, swarm)


class CheckpointFile:
    """A publisher whose payloads go to alternate slots of the file at `path`.

    The file is opened once and each payload written in place with one
    pwrite into the slot that does not hold the newest whole checkpoint, so
    a write cut short leaves that one. The file is made (or remade with
    larger slots, for a payload that does not fit) as a temporary file
    then `os.replace`, so it is never seen half made. No fsync: the writes
    of a killed process are in the page cache and reach the file; a power
    loss or a kernel crash may lose the newest checkpoints.
    """

    def __init__(self, path: Path, on_full: Callable[[str], None] | None = None) -> None:
        self.path = path
        self.on_full = on_full  # told once when the disk has no room: checkpoints are then skipped
        self.told = False
        self.fd = -1
        self.slot = 0
        self.seq = 0  # of the newest whole slot
        self.next = 0  # the slot to write next

    def _open(self) -> bool:
        """Open an existing checkpoint file to carry on writing it."""
        try:
            fd = os.open(self.path, os.O_RDWR)
        except FileNotFoundError:
            return False
        try:
            size = os.fstat(fd).st_size
            slots = read_slots(os.pread(fd, size, 0), str(self.path))
        except (CheckpointError, OSError):
            os.close(fd)
            return False  # not one to carry on: made anew
        newest = slots.newest()
        self.fd, self.slot = fd, slots.slot
        self.next, self.seq = (0, 0) if newest is None else (1 - newest[0], newest[1])
        return True

    def _make(self, record: bytes) -> None:
        """A new file holding `record` in slot 0, in place of the old one."""
        self.close()
        self.slot = _slot_size(len(record))
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            f.write(_header(self.slot) + record.ljust(2 * self.slot, b"\x00"))
        os.replace(tmp, self.path)
        self.fd = os.open(self.path, os.O_RDWR)
        self.next = 1

    def put(self, payload: bytes) -> None:
        """Write a checkpoint; on a full disk (ENOSPC, EDQUOT, EFBIG) it is
        skipped, said once (`on_full`): the run goes on, resumable from the
        last one that was written."""
        try:
            self._put(payload)
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise
            with contextlib.suppress(OSError):
                self.path.with_name(self.path.name + ".tmp").unlink()
            if not self.told and self.on_full is not None:
                self.told = True
                self.on_full(
                    f"cannot write the checkpoint {self.path}: {exc.strerror}; checkpoints are skipped"
                )

    def _put(self, payload: bytes) -> None:
        opened = self.fd >= 0 or self._open()
        self.seq += 1
        record = RECORD.pack(self.seq, len(payload), _crc(self.seq, payload)) + payload
        if not opened or len(record) > self.slot:
            self._make(record)
            return
        os.pwrite(self.fd, record, ALIGN + self.next * self.slot)
        self.next = 1 - self.next

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> CheckpointFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
