"""The world's attestation of sightings and the plausibility checks, in process.

Attested messages round-trip (fast and checked paths) and malformed proofs
are refused; a signature binds swarm, agent, tick and position; an honest
swarm with attestation on is the simulator bit for bit, under share=own and
share=relay; a neighbour's unattested offer is never adopted; and the
plausibility checks pass honest trajectories and refuse impossible ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from zswarm import wire
from zswarm.core.state import initial_world
from zswarm.params import Params
from zswarm.security import attest, certs
from zswarm.security.plausible import HISTORY, Plausibility
from zswarm.sim import engine
from zswarm.testing import MemorySwarm

NONE3 = (0.0, 0.0, wire.NONE_STAMP)


@pytest.fixture(scope="module")
def keys() -> tuple[attest.Signer, attest.Verifier]:
    private, public = attest.new_key_pair()
    return (attest.Signer(bytes.fromhex(private.decode()), "lab"),
            attest.Verifier(bytes.fromhex(public.decode()), "lab"))  # fmt: skip


def test_attested_messages_round_trip_and_bad_proofs_are_refused(
    keys: tuple[attest.Signer, attest.Verifier],
) -> None:
    signer, _ = keys
    obs = signer.attest(wire.Obs(3, 1, (1.0, 1.0), ((0, 1.5, 1.25),), (0, 1), False, True, 0.5))
    assert len(obs.proofs) == 1 and len(obs.proofs[0]) == wire.PROOF_BYTES
    assert wire.decode_obs(obs.encode(), 1, 8.0, 2, 1) == obs
    st = wire.State(3, 1, (1.0, 1.0), 2.0, True, (1.5, 1.25, 3), (1.5, 1.25, 3), 1, obs.proofs[0])
    assert wire.decode_state(st.encode(), 1, 8.0, 2) == st
    plain = wire.State(3, 1, (1.0, 1.0), 2.0, True, (1.5, 1.25, 3), (1.5, 1.25, 3))
    assert len(plain.encode()) < len(st.encode()) and wire.decode_state(plain.encode(), 1, 8.0, 2) == plain
    bad = [
        wire.State(3, 1, (1.0, 1.0), 2.0, True, (1.5, 1.25, 3), (1.5, 1.25, 3), 1, b"short"),  # not 64 bytes
        wire.State(3, 1, (1.0, 1.0), 2.0, False, NONE3, NONE3, 1, bytes(64)),  # a proof of nothing
    ]
    for b in bad:
        with pytest.raises(wire.WireError, match="shape"):
            wire.decode_state(b.encode(), 1, 8.0, 2)
    with pytest.raises(wire.WireError, match="id"):  # an origin outside [0, N)
        wire.decode_state(wire.State(3, 1, (1.0, 1.0), 2.0, True, (1.5, 1.25, 3), (1.5, 1.25, 3), 7,
                                     bytes(64)).encode(), 1, 8.0, 2)  # fmt: skip
    two = wire.Obs(3, 1, (1.0, 1.0), ((0, 1.5, 1.25),), (0, 1), False, True, 0.5, (bytes(64), bytes(64)))
    with pytest.raises(wire.WireError, match="shape"):  # not one proof per target
        wire.decode_obs(two.encode(), 1, 8.0, 2, 1)


def test_a_signature_binds_swarm_agent_tick_and_position(keys: tuple[attest.Signer, attest.Verifier]) -> None:
    signer, verifier = keys
    obs = signer.attest(wire.Obs(9, 2, (1.0, 1.0), ((0, 1.5, 1.25),), (2,), False, True, 0.5))
    proof = obs.proofs[0]
    assert verifier.valid(2, 9, 1.5, 1.25, proof)
    checked = verifier.verified
    assert verifier.valid(2, 9, 1.5, 1.25, proof) and verifier.verified == checked  # remembered
    for origin, tick, p0, p1 in ((3, 9, 1.5, 1.25), (2, 10, 1.5, 1.25), (2, 9, 1.5, 1.2500001)):
        assert not verifier.valid(origin, tick, p0, p1, proof)
    other = attest.Verifier(bytes.fromhex(attest.new_key_pair()[1].decode()), "lab")
    assert not other.valid(2, 9, 1.5, 1.25, proof), "another world's key"
    elsewhere = attest.Verifier(verifier._verify.__self__.public_bytes_raw(), "other")  # type: ignore[attr-defined]
    assert not elsewhere.valid(2, 9, 1.5, 1.25, proof), "another swarm"


def attested_swarm(p: Params, hub: bool = False) -> MemorySwarm:
    """An in-memory swarm whose world signs and whose agents check (through the hub, or directly)."""
    private, public = attest.new_key_pair()
    signer = attest.Signer(bytes.fromhex(private.decode()), "memory")
    verifier = attest.Verifier(bytes.fromhex(public.decode()), "memory")
    sw = MemorySwarm(p, hub=hub)
    sw.world.signer = signer
    for a in sw.agents.values():
        a.proofs = attest.Proofs(a.id, p.memory)
        a.attested = attest.AttestedDecision(verifier, a.proofs, p.share, p.memory)
    sw.verifier = verifier  # type: ignore[attr-defined]
    return sw


@pytest.mark.parametrize(("share", "hub"), [("own", False), ("relay", False), ("own", True), ("relay", True)])
def test_an_honest_attested_swarm_is_the_simulator_bit_for_bit(share: str, hub: bool) -> None:
    p = Params.from_dict({"n_agents": 6, "k": 3, "arena": 3.0, "seed": 1, "steps": 300, "share": share,
                          "policy": "nonevasive"})  # fmt: skip
    ref = engine.run(initial_world(p), p, p.steps, record=True)
    assert ref.trace is not None
    sw = attested_swarm(p, hub)
    sw.run()
    if hub:  # every decision came from a bundle, each carrying the states' attestations
        assert sw.hub_logic.bundles == p.steps and sw.hub_logic.drops.total() == 0
    tk = sw.ticks()
    assert len(tk) == p.steps
    for r in tk:
        assert np.abs(np.array(r["x"]) - ref.trace.x[r["t"]]).max() == 0.0, r["t"]
    assert (sw.world.step.tally.covered, sw.world.step.tally.engaged) == (ref.covered, ref.engaged)
    assert ref.engaged > 0 and sw.verifier.verified > 0, "no sighting was adopted: nothing was checked"  # type: ignore[attr-defined]
    assert all(a.drops.total() == 0 for a in sw.agents.values()), [
        a.drops.as_dict() for a in sw.agents.values()
    ]


def test_an_unattested_offer_is_never_adopted(keys: tuple[attest.Signer, attest.Verifier]) -> None:
    from zswarm.net.agent_logic import AgentLogic

    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    signer, verifier = keys
    k = wire.Keys("lab")
    obs = wire.Obs(4, 0, (4.0, 4.0), (), (0, 1, 2), True, True, 0.5).encode()
    lie = (6.0, 6.0, 4)
    for check, adopts in ((False, True), (True, False)):
        a = AgentLogic(0, p, k, 0.0, verifier=verifier if check else None)
        a.on_obs(k.obs(0), obs, now=0.0)
        a.on_state(k.state(1), wire.State(4, 1, (6.0, 6.0), 2.0, True, lie, lie, 1, bytes(64)).encode(), 0.0)
        out = a.on_state(k.state(2), wire.State(4, 2, (2.0, 2.0), 2.0, False, NONE3, NONE3).encode(), 0.0)
        assert [type(m).__name__ for _, m in out] == ["Cmd"]
        assert a.step.mem is not None and (a.step.mem.t_att == 4) == adopts
        assert a.drops.as_dict() == ({"attest": 1} if check else {})
    # The same offer with the world's signature of agent 1's sighting is adopted.
    proof = signer.attest(wire.Obs(4, 1, (6.0, 6.0), ((0, 6.0, 6.0),), (1,), False, True, 0.5)).proofs[0]
    a = AgentLogic(0, p, k, 0.0, verifier=verifier)
    a.on_obs(k.obs(0), obs, now=0.0)
    a.on_state(k.state(1), wire.State(4, 1, (6.0, 6.0), 2.0, True, lie, lie, 1, proof).encode(), 0.0)
    a.on_state(k.state(2), wire.State(4, 2, (2.0, 2.0), 2.0, False, NONE3, NONE3).encode(), 0.0)
    assert a.step.mem is not None and a.step.mem.t_att == 4 and a.drops.total() == 0
    # Under share=own an agent offering another's attested sighting as its own is refused.
    a = AgentLogic(0, p, k, 0.0, verifier=verifier)
    a.on_obs(k.obs(0), obs, now=0.0)
    a.on_state(k.state(2), wire.State(4, 2, (6.0, 6.0), 2.0, True, lie, lie, 1, proof).encode(), 0.0)
    a.on_state(k.state(1), wire.State(4, 1, (2.0, 2.0), 2.0, False, NONE3, NONE3).encode(), 0.0)
    assert a.step.mem is not None and a.step.mem.t_att != 4 and a.drops.as_dict() == {"attest": 1}


def test_bundles_carry_each_states_attestation_and_bad_ones_are_refused(
    keys: tuple[attest.Signer, attest.Verifier],
) -> None:
    signer, _ = keys
    proof = signer.attest(wire.Obs(4, 1, (6.0, 6.0), ((0, 6.0, 6.0),), (1,), False, True, 0.5)).proofs[0]
    lie = (6.0, 6.0, 4)
    states = [wire.State(4, 2, (2.0, 2.0), 2.0, False, NONE3, NONE3),
              wire.State(4, 1, (6.0, 6.0), 2.0, True, lie, lie, 1, proof)]  # fmt: skip
    b = wire.Bundle.of(4, states)
    assert (b.origins, b.proofs, b.vouchers()) == ((1, -1), (proof, b""), {1: (1, proof)})
    assert wire.decode_bundle(b.encode(), 8.0, 3) == b
    plain = wire.Bundle.of(4, [st for st in states if not st.proof])
    assert plain.origins == () and wire.decode_bundle(plain.encode(), 8.0, 3) == plain
    assert len(plain.encode()) < len(wire.Bundle.of(4, states[1:]).encode())
    bad = [
        wire.Bundle(b.t, b.ids, b.ticks, b.rows, b.offer_t, (1, 1), b.proofs),  # a signature of no offer
        wire.Bundle(b.t, b.ids, b.ticks, b.rows, b.offer_t, (5, -1), b.proofs),  # an origin outside [0, N)
        wire.Bundle(b.t, b.ids, b.ticks, b.rows, b.offer_t, (-2, -1), b.proofs),  # neither
    ]
    for wrong in bad:
        with pytest.raises(wire.WireError, match="shape"):
            wire.decode_bundle(wrong.encode(), 8.0, 3)
    short = wire.Bundle(b.t, b.ids, b.ticks, b.rows, b.offer_t, b.origins, (proof[:-1], b""))
    with pytest.raises(wire.WireError, match="shape"):  # a signature column one byte short
        wire.decode_bundle(short.encode(), 8.0, 3)


def test_an_unattested_offer_in_a_bundle_is_never_adopted(
    keys: tuple[attest.Signer, attest.Verifier],
) -> None:
    from zswarm.net.agent_logic import AgentLogic

    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    signer, verifier = keys
    k = wire.Keys("lab")
    obs = wire.Obs(4, 0, (4.0, 4.0), (), (0, 1, 2), True, True, 0.5).encode()
    lie = (6.0, 6.0, 4)
    proof = signer.attest(wire.Obs(4, 1, (6.0, 6.0), ((0, 6.0, 6.0),), (1,), False, True, 0.5)).proofs[0]
    honest = wire.State(4, 2, (2.0, 2.0), 2.0, False, NONE3, NONE3)
    # A made-up signature, the world's, and none at all: no row of that
    # bundle is attested, so it carries no attestation columns.
    for signature, adopts in ((bytes(64), False), (proof, True), (b"", False)):
        a = AgentLogic(0, p, k, 0.0, use_hub=True, verifier=verifier)
        a.on_hub(k.hub_alive, True, 0.0)
        assert not a.reads_directly()
        a.on_obs(k.obs(0), obs, now=0.0)
        liar = wire.State(4, 1, (6.0, 6.0), 2.0, True, lie, lie, 1 if signature else -1, signature)
        out = a.on_bundle(k.hub_states, wire.Bundle.of(4, [honest, liar]).encode(), 0.0)
        assert [type(m).__name__ for _, m in out] == ["Cmd"]
        assert a.step.mem is not None and (a.step.mem.t_att == 4) == adopts
        assert a.drops.as_dict() == ({} if adopts else {"attest": 1})


def test_the_hub_refuses_implausible_states_as_an_agent_would() -> None:
    from zswarm.net.hub_logic import HubLogic

    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    k = wire.Keys("lab")
    hub = HubLogic(p, k, 0.0)
    hub.on_state(k.state(1), wire.State(3, 1, (1.0, 1.0), 2.0, False, NONE3, NONE3).encode(), 0.0)
    far = (1.0 + 2 * p.radius, 1.0, 4)  # a fresh sighting beyond rho of its own pose
    hub.on_state(k.state(1), wire.State(4, 1, (1.0, 1.0), 2.0, True, far, far).encode(), 0.0)
    hub.on_state(k.state(1), wire.State(4, 1, (7.0, 7.0), 2.0, False, NONE3, NONE3).encode(), 0.0)
    assert hub.drops.as_dict() == {"sighting": 1, "pose": 1}


def test_plausibility_passes_honest_moves_and_refuses_impossible_ones() -> None:
    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    check = Plausibility(p)
    v, rho = p.v_agent, p.radius
    for t in range(5):  # at full speed along a diagonal, sighting just within rho
        x = (1.0 + t * v / 2**0.5, 1.0 + t * v / 2**0.5)
        check.check(
            wire.State(t, 1, x, 2.0, True, (x[0] + 0.999 * rho, x[1], t), (x[0] + 0.999 * rho, x[1], t))
        )
    check.check(
        wire.State(7, 1, (1.0 + 6 * v / 2**0.5, 1.0 + 6 * v / 2**0.5), 2.0, False, NONE3, NONE3)
    )  # a gap
    check.check(
        wire.State(2, 1, (1.0 + 2 * v / 2**0.5, 1.0 + 2 * v / 2**0.5), 2.0, True, NONE3, NONE3)
    )  # late
    with pytest.raises(wire.WireError, match="pose"):
        check.check(wire.State(8, 1, (5.0, 5.0), 2.0, False, NONE3, NONE3))
    with pytest.raises(wire.WireError, match="pose"):  # an old tick cannot reset the record either
        check.check(wire.State(0, 1, (5.0, 5.0), 2.0, False, NONE3, NONE3))
    x = (1.0 + 7 * v / 2**0.5, 1.0 + 7 * v / 2**0.5)
    with pytest.raises(wire.WireError, match="sighting"):  # a fresh sighting beyond rho
        check.check(
            wire.State(8, 1, x, 2.0, True, (x[0] + 1.01 * rho, x[1], 8), (x[0] + 1.01 * rho, x[1], 8))
        )
    with pytest.raises(wire.WireError, match="sighting"):  # an old one, beyond rho of where it was then
        check.check(wire.State(8, 1, x, 2.0, True, (6.0, 6.0, 3), (6.0, 6.0, 3)))
    check.forget()  # the receiver's world restarted: anything goes once
    check.check(wire.State(0, 1, (5.0, 5.0), 2.0, False, NONE3, NONE3))


def test_the_secure_folder_holds_what_each_process_needs_private_files_private(tmp_path: Path) -> None:
    files = certs.make_secure_dir(tmp_path / "s", "lab", 2, hosts=["192.168.1.10", "robot-lab.local"])
    assert set(files.configs) >= {"router", "world", "monitor", "hub", "up", "agent0", "agent1"}
    private = [p for p in files.folder.iterdir() if p.suffix in (".key", ".txt", ".json5")]
    private = [p for p in private if p.name != "router.json5"]  # rules and paths, no password
    # keys (CA, router, 8 users with dash and record, the world's), users.txt, 8 configs
    assert len(private) == 11 + 1 + 8
    for path in private:
        assert path.stat().st_mode & 0o077 == 0, f"{path.name} is readable by others"
    text = files.configs["agent1"].read_text()
    assert "agent1.pem" in text and "enable_mtls" in text and "agent0" not in text
    with pytest.raises(ValueError, match="host"):
        certs.make_secure_dir(tmp_path / "t", "lab", 2, hosts=["bad host/"])


def test_plausibility_keeps_a_senders_newest_poses_only() -> None:
    p = Params.from_dict({"n_agents": 3, "k": 2, "arena": 8.0, "seed": 5, "steps": 10})
    check = Plausibility(p)
    for t in range(HISTORY + 10):
        check.check(wire.State(t, 1, (1.0, 1.0), 2.0, False, NONE3, NONE3))
    assert list(check.poses[1]) == list(range(10, HISTORY + 10))
    # A sighting older than the poses kept is not judged: nothing to judge it by.
    check.check(wire.State(HISTORY + 10, 1, (1.0, 1.0), 2.0, True, (7.0, 7.0, 5), (7.0, 7.0, 5)))
    with pytest.raises(wire.WireError, match="sighting"):  # one within them is
        check.check(wire.State(HISTORY + 11, 1, (1.0, 1.0), 2.0, True, (7.0, 7.0, 12), (7.0, 7.0, 12)))


def test_the_world_signs_its_ticks_and_a_monitor_with_its_key_logs_only_those(
    keys: tuple[attest.Signer, attest.Verifier],
) -> None:
    from dataclasses import replace

    from zswarm.net.monitor_logic import RECORD, MonitorLogic

    signer, verifier = keys
    p = Params.from_dict({"n_agents": 2, "k": 1, "arena": 8.0, "seed": 5, "steps": 3})
    k = wire.Keys("lab")
    plain = [wire.Tick(t=t, ids=(0, 1), x=(1.0, 1.0, 2.0, 2.0), s=(False, True), y=(3.0, 3.0),
                       covered=(False,), engaged=1, covered_sum=0, engaged_sum=t + 1, steps=t + 1, late=(),
                       duration=0.01, lockstep=True, final=t == 2, dropped={}) for t in range(3)]  # fmt: skip
    signed = [signer.sign_tick(tk) for tk in plain]
    raw = signed[0].encode()
    assert len(raw) == len(plain[0].encode()) + 2 + wire.TICK_PROOF_BYTES  # one bin field more
    assert wire.decode_tick(raw, 8.0, 2, 1) == signed[0] and verifier.valid_tick(signed[0])
    other = attest.Signer(bytes.fromhex(attest.new_key_pair()[0].decode()), "lab")
    bad = {
        "unsigned": plain[1],
        "another key": other.sign_tick(plain[1]),
        "altered after signing": replace(signed[1], x=(0.0, 0.0, 2.0, 2.0)),
        "another swarm's": attest.Signer(bytes.fromhex(attest.new_key_pair()[0].decode()), "lab2").sign_tick(
            plain[1]
        ),
        "a sighting's signature": replace(plain[1], proof=signer.attest(
            wire.Obs(1, 0, (1.0, 1.0), ((0, 3.0, 3.0),), (0, 1), False, True, 0.5)).proofs[0]),
    }  # fmt: skip
    m = MonitorLogic(p, k, 0.0, verifier=verifier)
    m.start("lab", 0.0)
    logged = []
    for tk in [signed[0], *bad.values(), signed[1], signed[2]]:
        for key, msg in m.on_tick(k.tick, tk.encode(), 1.0):
            if key == RECORD and "event" not in msg.fields:  # type: ignore[attr-defined]
                logged.append(msg.fields["t"])  # type: ignore[attr-defined]
    assert logged == [0, 1, 2] and m.done
    assert m.untrusted == {"signature": len(bad)}
    with pytest.raises(wire.WireError, match="shape"):  # a signature of the wrong size
        wire.decode_tick(replace(signed[0], proof=b"short").encode(), 8.0, 2, 1)
