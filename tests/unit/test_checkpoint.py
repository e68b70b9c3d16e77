"""The world's checkpoint file: two slots written in turn, the newest whole
one loaded, a torn one passed over, another run's refused, a finished
run's ignored."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from zswarm.net import checkpoint
from zswarm.net.checkpoint import ALIGN, RECORD, Checkpoint, CheckpointError, CheckpointFile
from zswarm.net.world_node import resume_from
from zswarm.params import ParamError, Params
from zswarm.testing import MemorySwarm

P = Params.from_dict({"n_agents": 5, "k": 3, "arena": 8.0, "seed": 5, "steps": 60})
SWARM = "memory"  # MemorySwarm's


@pytest.fixture(scope="module")
def saved() -> list[Checkpoint]:
    """The world's checkpoints of ticks 10, 11 and 12 of a real (in-memory) run."""
    sw = MemorySwarm(P, hub=False, checkpoints=True)
    out = []
    for t in (10, 11, 12):
        sw.run(until=lambda t=t: sw.world.step.t >= t)  # type: ignore[misc]
        out.append(sw.world.checkpoint())
    assert [cp.t for cp in out] == [10, 11, 12]
    return out


def write(path: Path, cps: list[Checkpoint]) -> None:
    with CheckpointFile(path) as f:
        for cp in cps:
            f.put(cp.encode())


def same(a: Checkpoint | None, b: Checkpoint) -> bool:
    return a is not None and a.encode() == b.encode()


def slot_at(i: int, path: Path) -> int:
    return ALIGN + i * checkpoint.read_slots(path.read_bytes(), "f").slot


def test_the_newest_is_loaded_and_a_reopened_file_carries_on(tmp_path: Path, saved: list[Checkpoint]) -> None:
    path = tmp_path / "w.ckpt"
    assert checkpoint.load(path, P, SWARM) is None, "no file: no checkpoint"
    write(path, saved[:2])
    loaded = checkpoint.load(path, P, SWARM)
    assert same(loaded, saved[1]) and loaded is not None
    assert np.array_equal(loaded.x, saved[1].x) and np.array_equal(loaded.targets.y, saved[1].targets.y)
    write(path, saved[2:])  # a restarted world writes the slot of the older one
    assert same(checkpoint.load(path, P, SWARM), saved[2])
    slots = checkpoint.read_slots(path.read_bytes(), "f")
    assert slots.whole[0] is not None and slots.whole[1] is not None, "the previous one is kept"
    assert slots.whole[0][1] == saved[2].encode()


@pytest.mark.parametrize("how", ["corrupt", "truncate", "half_written"])
def test_a_torn_slot_leaves_the_other(tmp_path: Path, saved: list[Checkpoint], how: str) -> None:
    """Slot 1 holds the newest (tick 11) and is torn: tick 10's is loaded,
    and a world resumed from it writes over the torn slot, not over tick 10."""
    path = tmp_path / "w.ckpt"
    write(path, saved[:2])
    at = slot_at(1, path)
    if how == "corrupt":
        raw = bytearray(path.read_bytes())
        raw[at + RECORD.size + 100] ^= 0x40
        path.write_bytes(bytes(raw))
    elif how == "truncate":
        os.truncate(path, at + RECORD.size + 200)
    else:  # a kill in the middle of the write of tick 12 into slot 1
        record = checkpoint.RECORD.pack(3, len(saved[2].encode()), 0)[:-4]
        with open(path, "r+b") as f:
            f.seek(at)
            f.write(record + b"\x00" * 4 + saved[2].encode()[:300])
    assert same(checkpoint.load(path, P, SWARM), saved[0])
    write(path, saved[2:])
    slots = checkpoint.read_slots(path.read_bytes(), "f")
    assert slots.whole[0] is not None and slots.whole[0][1] == saved[0].encode(), "tick 10's kept"
    assert same(checkpoint.load(path, P, SWARM), saved[2])


def test_a_first_write_cut_short_is_no_checkpoint_but_two_torn_slots_are_refused(
    tmp_path: Path, saved: list[Checkpoint]
) -> None:
    path = tmp_path / "w.ckpt"
    write(path, saved[:2])
    raw = bytearray(path.read_bytes())
    zero = bytes(RECORD.size)
    raw[slot_at(1, path) : slot_at(1, path) + RECORD.size] = zero  # slot 1 empty
    raw[slot_at(0, path) + RECORD.size + 10] ^= 1  # slot 0 torn
    path.write_bytes(bytes(raw))
    assert checkpoint.load(path, P, SWARM) is None
    write(path, saved[:2])
    raw = bytearray(path.read_bytes())
    for i in (0, 1):
        raw[slot_at(i, path) + RECORD.size + 10] ^= 1
    path.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"both slots of .* are corrupt"):
        checkpoint.load(path, P, SWARM)


def test_a_payload_larger_than_its_slot_remakes_the_file(tmp_path: Path, saved: list[Checkpoint]) -> None:
    path = tmp_path / "w.ckpt"
    write(path, saved[:1])
    small = checkpoint.read_slots(path.read_bytes(), "f").slot
    big = saved[1]
    big = Checkpoint(**{**{f: getattr(big, f) for f in big.__slots__}, "unsent_tick": b"x" * 3 * small})
    write(path, [big])
    assert checkpoint.read_slots(path.read_bytes(), "f").slot > small
    assert same(checkpoint.load(path, P, SWARM), big)
    assert not path.with_name(path.name + ".tmp").exists()


def test_a_file_that_is_no_checkpoint_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "w.ckpt"
    path.write_bytes(b"{}\n" * 100)
    with pytest.raises(ParamError, match=r"--checkpoint .*w\.ckpt: .* is not a zswarm world checkpoint file"):
        resume_from(path, P, SWARM)


def test_a_checkpoint_of_another_swarm_or_other_parameters_is_refused(
    tmp_path: Path, saved: list[Checkpoint]
) -> None:
    path = tmp_path / "w.ckpt"
    write(path, saved[:1])
    with pytest.raises(ParamError, match=r"of swarm 'memory', not 'lab'; remove it or give another file"):
        resume_from(path, P, "lab")
    other = Params.from_dict({**P.to_dict(), "k": 2, "seed": 6})
    with pytest.raises(ParamError, match=r"of other parameters: k=3 \(now 2\), seed=5 \(now 6\)"):
        resume_from(path, other, SWARM)
    assert same(resume_from(path, P, SWARM), saved[0]), "its own run's is resumed"


def test_a_finished_runs_checkpoint_is_ignored(tmp_path: Path) -> None:
    """The world writes the finished run's state at its end; started again
    with the same file it begins a new run, whose checkpoints then win."""
    sw = MemorySwarm(P, hub=False, checkpoints=True)
    sw.run()
    assert sw.world.step.t == P.steps
    path = tmp_path / "w.ckpt"
    write(path, [sw.world.checkpoint()])
    assert resume_from(path, P, SWARM) is None
    fresh = MemorySwarm(P, hub=False, checkpoints=True)
    fresh.run(until=lambda: fresh.world.step.t >= 3)
    write(path, [fresh.world.checkpoint()])
    loaded = resume_from(path, P, SWARM)
    assert loaded is not None and loaded.t == 3


@pytest.mark.parametrize(
    ("deadline", "down", "exact"),
    # 1.13498 s: the detail rounds it to 1.135, which the sentence must say as 1.14, not 1.13
    [(1.0, 0.0, True), (1.0, 0.39, False), (1.0, 2.0, False), (1.0, 1.13498, False), (10.0, 30.0, True)],
)
def test_a_resumed_world_says_whether_its_run_is_still_the_simulators(
    deadline: float, down: float, exact: bool
) -> None:
    """world_resume says how long the world was down (from the checkpoint's
    close) and, in lockstep, whether anyone's wait for a tick's states (0.4
    of the deadline, less a margin for the messages) may have ended while the
    world was down: waits stop once the world's token is gone, at most a
    lease (1 s) after it stopped, so only a shorter wait than that can end;
    then the run may differ from the checkpoint's tick on."""
    sw = MemorySwarm(P, hub=True, checkpoints=True, deadline=deadline)
    sw.run(until=lambda: sw.world.step.t >= 20)
    cp = sw.world.checkpoint()
    assert cp.wall == sw.world.closed_at == sw.clock.now, "a checkpoint is written as its tick closes"
    sw.stop("world")
    sw.bus.pump()
    sw.clock.now += down
    sw.start_world(checkpoint.decode(sw.saved.latest, P, SWARM))
    sw.run(until=lambda: sw.world.step.t >= 21)
    (resume,) = [r for r in sw.records.records if r.get("event") == "world_resume"]
    detail = resume["detail"]
    wait = 0.4 * deadline
    assert detail["from_tick"] == 20 and detail["wait_s"] == wait
    assert detail["down_s"] == pytest.approx(down, abs=5e-4)
    log = sw.processes["world"].log.lines[0]
    if exact:
        assert detail["exact"] is True and "may_differ_from" not in detail and "why" not in detail
        assert log.endswith("agent(s) alive"), log
    else:
        assert detail["exact"] is False and detail["may_differ_from"] == 20
        down_s = detail["down_s"]
        assert detail["why"].startswith(
            f"down {down_s:.2f} s, its token may outlive it by a lease (1 s), more than the {wait:g} s"
        )
        assert detail["why"] in log
    sw.run()
    assert [r["t"] for r in sw.ticks()] == list(range(P.steps)), "and every tick is logged once"


def test_a_checkpoint_holds_the_time_its_tick_closed(tmp_path: Path, saved: list[Checkpoint]) -> None:
    path = tmp_path / "w.ckpt"
    write(path, saved)
    loaded = checkpoint.load(path, P, SWARM)
    assert loaded is not None and loaded.wall == saved[-1].wall
    assert [cp.wall for cp in saved] == sorted(cp.wall for cp in saved)


def test_a_resumed_worlds_summary_times_the_whole_run_not_only_its_own_part() -> None:
    sw = MemorySwarm(P, hub=False, checkpoints=True)
    sw.run(until=lambda: sw.world.step.t >= 20)
    first = sw.world.started + sw.world.wall_offset  # Unix time of tick 0
    sw.stop("world")
    sw.bus.pump()
    sw.clock.now += 7.0  # down for 7 s
    sw.start_world(checkpoint.decode(sw.saved.latest, P, SWARM))
    resumed_at = sw.clock.now
    sw.run(until=lambda: sw.world.done)
    world = sw.world
    assert world.started == pytest.approx(resumed_at, abs=1.0), "this instance began after the restart"
    whole = world.ended + world.wall_offset - first
    assert world.summary()["seconds"] == pytest.approx(whole) and whole >= 7.0 + (world.ended - world.started)
    again = checkpoint.decode(world.checkpoint().encode(), P, SWARM)
    assert again.started_wall == pytest.approx(first), "the next instance would time it the same way"
