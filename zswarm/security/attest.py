"""The world's attestation of sightings: agents adopt only sightings the world signed.

With a signing key (`zswarm world --sign-key FILE`) the world signs each
target it reports to agent i at tick t (Ed25519 over `sighting_message`) and
every Tick it publishes (`Signer.sign_tick`); an agent given the public key
(`--world-key`) adopts a neighbour's offer only if its signature verifies
(`AttestedDecision`), and a monitor given it logs only the world's own ticks
(`Verifier.valid_tick`). docs/deployment.md, "Sightings an agent cannot have
made" and "Security: keys, records and costs".
"""

from __future__ import annotations

import argparse
import struct
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from zswarm.params import ConfigError

if TYPE_CHECKING:
    from zswarm.wire import Obs, State, Tick

T = TypeVar("T")


class CandidateRows(Protocol):
    """What a decision reads of its candidates (as `zswarm.net.agent_step.CandidateRows`):
    ids ascending, four numbers a row (x0, x1, offered p0, p1), the offered stamps."""

    ids: Sequence[int]
    rows: Sequence[float]
    share_t: Sequence[int]

    def with_share_t(self: R, share_t: Sequence[int]) -> R:
        """The same rows with these offered stamps."""
        ...


R = TypeVar("R", bound=CandidateRows)

PROOF_BYTES = 64  # an Ed25519 signature
NONE_STAMP = -(2**62)  # an empty memory slot (as zswarm.core.state.NONE)
_DOMAIN = b"zswarm sighting 1\x00"
_FIELDS = struct.Struct("<qqdd")  # agent id, tick, target x, target y
_CACHE = 4096  # signatures remembered as checked (a few ticks of a large swarm)


def sighting_message(swarm: str, agent: int, tick: int, y0: float, y1: float) -> bytes:
    """What the world signs: a sighting of the target at (y0, y1) by `agent` at `tick`."""
    return _DOMAIN + swarm.encode() + b"\x00" + _FIELDS.pack(agent, tick, y0, y1)


_TICK_DOMAIN = b"zswarm tick 1\x00"


def tick_message(swarm: str, unsigned: bytes) -> bytes:
    """What the world signs of a Tick: its encoding without the signature
    (`wire.Tick.unsigned`), under the swarm id. Its own domain string: a
    sighting's signature never passes for a tick's, nor the other way."""
    return _TICK_DOMAIN + swarm.encode() + b"\x00" + unsigned


def new_key_pair() -> tuple[bytes, bytes]:
    """A fresh Ed25519 key pair as the two files' contents (hex lines): private, public."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    key = Ed25519PrivateKey.generate()
    raw = key.private_bytes(serialization.Encoding.Raw, serialization.PrivateFormat.Raw,
                            serialization.NoEncryption())  # fmt: skip
    pub = key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return raw.hex().encode() + b"\n", pub.hex().encode() + b"\n"


def _read_key(path: str | Path, flag: str) -> bytes:
    try:
        text = Path(path).read_text().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{flag} {path}: cannot be read ({exc})") from None
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raw = b""
    if len(raw) != 32:
        raise ConfigError(f"{flag} {path}: not an Ed25519 key (64 hex digits on one line)")
    return raw


class Signer:
    """The world's half: signs every target sighting it reports."""

    def __init__(self, private_key: bytes, swarm: str) -> None:
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

        self._sign: Callable[[bytes], bytes] = Ed25519PrivateKey.from_private_bytes(private_key).sign
        self.swarm = swarm

    @classmethod
    def from_file(cls, path: str | Path, swarm: str) -> Signer:
        return cls(_read_key(path, "--sign-key"), swarm)

    def sign_tick(self, tick: Tick) -> Tick:
        """The Tick with the world's signature of it (the monitor checks it)."""
        return replace(tick, proof=self._sign(tick_message(self.swarm, tick.unsigned())))

    def attest(self, obs: Obs) -> Obs:
        """The Obs with one signature per target it reports (in place: it is not sent yet)."""
        if obs.targets:
            sw, i, t, sign = self.swarm, obs.id, obs.t, self._sign
            obs.proofs = tuple(sign(sighting_message(sw, i, t, y0, y1)) for _, y0, y1 in obs.targets)
        return obs


class Verifier:
    """An agent's half: checks a sighting's signature against the world's public key."""

    def __init__(self, public_key: bytes, swarm: str) -> None:
        from cryptography.exceptions import InvalidSignature
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

        self._verify: Callable[[bytes, bytes], None] = Ed25519PublicKey.from_public_bytes(public_key).verify
        self._invalid = InvalidSignature
        self.swarm = swarm
        self.checked: dict[bytes, bytes] = {}  # signature -> the message it verified
        self.verified = 0  # signatures actually checked (not remembered)

    @classmethod
    def from_file(cls, path: str | Path, swarm: str) -> Verifier:
        return cls(_read_key(path, "--world-key"), swarm)

    def valid_tick(self, tick: Tick) -> bool:
        """Whether the world signed this Tick (one verification; ticks never repeat)."""
        if len(tick.proof) != PROOF_BYTES:
            return False
        try:
            self._verify(tick.proof, tick_message(self.swarm, tick.unsigned()))
        except self._invalid:
            return False
        return True

    def valid(self, origin: int, stamp: int, p0: float, p1: float, proof: bytes) -> bool:
        if len(proof) != PROOF_BYTES or origin < 0 or stamp < 0:
            return False
        msg = sighting_message(self.swarm, origin, stamp, p0, p1)
        if self.checked.get(proof) == msg:
            return True
        self.verified += 1
        try:
            self._verify(proof, msg)
        except self._invalid:
            return False
        if len(self.checked) >= _CACHE:
            self.checked.clear()
        self.checked[proof] = msg
        return True


class Proofs:
    """The signatures an agent holds for the sightings in its memory.

    Keyed by (stamp, p0, p1): its own sighting (from the Obs) and what it
    adopted (from the neighbour's State), so that a State offering either
    carries the origin's signature. Entries older than the memory M go.
    """

    def __init__(self, agent_id: int, memory: int) -> None:
        self.id = agent_id
        self.memory = memory
        self.held: dict[tuple[int, float, float], tuple[int, bytes]] = {}

    def observed(self, obs: Obs, state: State) -> None:
        """After the agent's own sighting (step 3): keep its signature; sign the State's offer."""
        p0, p1, stamp = state.own
        if stamp == obs.t:  # a new sighting: the target it chose, by its exact position
            for (_, y0, y1), proof in zip(obs.targets, obs.proofs, strict=False):
                if y0 == p0 and y1 == p1:
                    self.held[(stamp, p0, p1)] = (self.id, proof)
                    break
        if obs.t % 16 == 0 and self.held:
            oldest = obs.t - self.memory
            self.held = {k: v for k, v in self.held.items() if k[0] >= oldest}
        self.sign(state)

    def sign(self, state: State) -> None:
        """Put the offer's attestation in the State (before it is sent)."""
        f0, f1, stamp = state.offer
        got = self.held.get((stamp, f0, f1)) if stamp != NONE_STAMP else None
        state.origin, state.proof = got if got is not None else (-1, b"")

    def adopted(self, key: tuple[int, float, float], proof: tuple[int, bytes]) -> None:
        self.held[key] = proof


class AttestedDecision:
    """Steps 4-8 adopting only attested sightings.

    The decision runs as without attestation; if it adopts a neighbour's
    offer, that offer's signature is checked, and if no candidate offering
    it can vouch for it, those offers are emptied (counted) and the agent
    decides again from the same memory. Honest offers verify, so an honest
    swarm decides exactly as an unattested one.
    """

    def __init__(self, verifier: Verifier, proofs: Proofs, share: str, memory: int) -> None:
        self.verifier, self.proofs = verifier, proofs
        self.relay = share == "relay"
        self.memory = memory

    def vouched(self, sender: int, voucher: tuple[int, bytes], stamp: int, p: tuple[float, float]) -> bool:
        origin, proof = voucher
        if not proof or (not self.relay and origin != sender):
            return False  # under share=own an agent offers only what it sighted itself
        return self.verifier.valid(origin, stamp, p[0], p[1], proof)

    def decide(
        self, decide: Callable[[R], tuple[T, Any]], mem: Any, rows: R, t: int,
        vouchers: Callable[[], dict[int, tuple[int, bytes]]], refuse: Callable[[str], None],
    ) -> T:  # fmt: skip
        """`decide(rows)` (the agent's step from memory `mem`: its result and
        the memory after) until what it adopts is attested; its result.

        `vouchers()` gives each candidate's (origin, signature) of its offer
        by id, from its State or the hub's Bundle; `refuse` is told of each
        offer emptied.
        """
        own_t = _own_stamp(mem, t, self.relay, self.memory)
        while True:
            out, after = decide(rows)
            stamp = after.t_att
            if stamp == NONE_STAMP or stamp <= own_t:
                return out  # nothing adopted: its own memory or nothing
            p = after.p_att
            offering = [q for q, i in enumerate(rows.ids) if i != self.proofs.id and rows.share_t[q] == stamp
                        and rows.rows[4 * q + 2] == p[0] and rows.rows[4 * q + 3] == p[1]]  # fmt: skip
            held = vouchers()
            for q in offering:
                sender = rows.ids[q]
                voucher = held.get(sender)
                if voucher is not None and self.vouched(sender, voucher, stamp, p):
                    self.proofs.adopted((stamp, p[0], p[1]), voucher)
                    return out
            share_t = list(rows.share_t)
            for q in offering:
                share_t[q] = NONE_STAMP
                refuse(f"agent {rows.ids[q]} offered a sighting at tick {stamp} the world did not attest")
            rows = rows.with_share_t(share_t)


def _own_stamp(mem: Any, t: int, relay: bool, memory: int) -> int:
    """The stamp of what the agent offers itself (one_agent.shared_memory_one), NONE if expired."""
    own = mem.t_self
    if relay and t <= mem.t_att + memory and mem.t_att > mem.t_self:
        own = mem.t_att
    return own if t <= own + memory else NONE_STAMP


def add_world_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    parser.add_argument(
        "--sign-key", metavar="FILE",
        help="attest every sighting with this Ed25519 key (world-sign.key of `zswarm up --secure`)",
    )  # fmt: skip


def add_monitor_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--world-key", metavar="FILE",
        help="log only Ticks the world signed, checked with this public key (world-sign.pub)",
    )  # fmt: skip


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--world-key", metavar="FILE",
        help="adopt only sightings the world attested, checked with this public key (world-sign.pub)",
    )  # fmt: skip


def signer_of(args: argparse.Namespace) -> Signer | None:
    path = getattr(args, "sign_key", None)
    return Signer.from_file(path, args.swarm) if path else None


def verifier_of(args: argparse.Namespace) -> Verifier | None:
    path = getattr(args, "world_key", None)
    return Verifier.from_file(path, args.swarm) if path else None
