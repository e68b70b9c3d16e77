"""up's OOM choice and its words for a child that cannot be started (zswarm.launch.limits).

A fake /proc in a scratch folder stands for the kernel's: what is written to
each process's oom_score_adj, and a write the kernel refuses (a folder where
the file should be makes the write fail as a refused one does).
"""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from zswarm.launch import limits


def fake_proc(tmp_path: Path, pids: list[str]) -> Path:
    for pid in pids:
        (tmp_path / pid).mkdir(parents=True)
        (tmp_path / pid / "oom_score_adj").write_text("0\n")
    return tmp_path


def test_agents_are_the_oom_killers_first_choice_and_the_router_and_world_its_last() -> None:
    table = limits.OOM_SCORE_ADJ
    assert max(table, key=lambda k: table[k]) == "agent"
    assert table["agent"] > table["hub"] > table["monitor"] > table["world"] > 0
    assert table["router"] == min(table.values())
    assert limits.UP_OOM_SCORE_ADJ < 0
    assert limits.kind_of("agent12") == "agent" and limits.kind_of("agentx") == "agentx"


def test_up_lowers_its_own_score_and_raises_each_childs_by_kind(tmp_path: Path) -> None:
    proc = fake_proc(tmp_path, ["self", "11", "12", "13"])
    said: list[str] = []
    oom = limits.OomScores(said.append, proc)
    assert oom.lower_self()
    for name, pid in (("agent0", 11), ("world", 12), ("nobody", 13)):
        oom.raise_child(name, pid)
    assert (proc / "self" / "oom_score_adj").read_text() == f"{limits.UP_OOM_SCORE_ADJ}\n"
    assert (proc / "11" / "oom_score_adj").read_text() == f"{limits.OOM_SCORE_ADJ['agent']}\n"
    assert (proc / "12" / "oom_score_adj").read_text() == f"{limits.OOM_SCORE_ADJ['world']}\n"
    assert (proc / "13" / "oom_score_adj").read_text() == "0\n"  # not a kind up starts: left alone
    assert said == []


def test_a_score_it_may_not_set_is_said_once_and_stops_nothing(tmp_path: Path) -> None:
    for pid in ("self", "11", "12"):
        (tmp_path / pid / "oom_score_adj").mkdir(parents=True)  # the write fails, as a refused one
    said: list[str] = []
    oom = limits.OomScores(said.append, tmp_path)
    assert not oom.lower_self()
    oom.raise_child("agent0", 11)
    oom.raise_child("agent1", 12)
    assert len(said) == 2, said  # its own score once, the children's once
    assert "CAP_SYS_RESOURCE" in said[0] and "agents first" in said[0]
    assert "agent0" in said[1] and "said once" in said[1]


@pytest.mark.parametrize("exc", [BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable"),
                                 OSError(errno.ENOMEM, "Cannot allocate memory")])  # fmt: skip
def test_a_spawn_at_the_process_limit_names_the_process_and_the_limits(exc: OSError) -> None:
    err = limits.spawn_error("agent7", exc)
    text = str(err)
    assert isinstance(err, RuntimeError)
    assert text.startswith("cannot start agent7: ") and exc.strerror is not None and exc.strerror in text
    assert "limit of processes or threads" in text and "ulimit -u" in text


def test_another_spawn_failure_names_the_process_only() -> None:
    text = str(limits.spawn_error("world", FileNotFoundError(errno.ENOENT, "No such file or directory")))
    assert text == "cannot start world: No such file or directory"


def test_the_children_are_started_through_the_spawn_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zswarm.launch import supervise

    def at_the_limit(*args: object, **kwargs: object) -> None:
        raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")

    monkeypatch.setattr(supervise.subprocess, "Popen", at_the_limit)
    kids = supervise.Children(tmp_path, lambda kind, subject, detail: None, 3)
    with pytest.raises(limits.SpawnError, match="cannot start agent2: Resource temporarily unavailable"):
        kids.start("agent2", ["agent", "--id", "2"])


def test_processes_json_up_cannot_write_is_said_once_and_the_run_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from zswarm.launch import supervise

    kids = supervise.Children(tmp_path / "gone", lambda kind, subject, detail: None, 3)  # no such folder
    kids.record()
    kids.record()
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("zswarm up: error: cannot write ") and "goes on" in out[0], out


@pytest.mark.parametrize(
    ("line", "folder"), [("0::/user.slice/x", "user.slice/x"), ("8:pids:/lab", "pids/lab")]
)
def test_the_cgroups_pid_limit_is_read_from_v2_or_v1(tmp_path: Path, line: str, folder: str) -> None:
    proc, sys_fs = tmp_path / "proc", tmp_path / "cgroup"
    (proc / "self").mkdir(parents=True)
    (proc / "self" / "cgroup").write_text(f"4:memory:/m\n{line}\n")
    (sys_fs / folder).mkdir(parents=True)
    (sys_fs / folder / "pids.max").write_text("64\n")
    (sys_fs / folder / "pids.current").write_text("63\n")
    assert limits.cgroup_pids_max(proc, sys_fs) == "63/64"


class Done:
    pid, returncode = 4242, 1

    def poll(self) -> int:
        return 1


def ended_with(tmp_path: Path, last: str) -> tuple[object, list[tuple[str, str, dict[str, object]]]]:
    from zswarm.launch import supervise

    (tmp_path / "agent3.log").write_text(f"starting\n{last}\n\n")
    said: list[tuple[str, str, dict[str, object]]] = []
    kids = supervise.Children(tmp_path, lambda kind, subject, detail: said.append((kind, subject, detail)), 3)
    kids.kids["agent3"] = supervise.Child("agent3", [], "never", None, Done())  # type: ignore[arg-type]
    return kids, said


def test_a_child_that_fails_has_the_last_line_of_its_log_in_its_exit(tmp_path: Path) -> None:
    kids, said = ended_with(tmp_path, "ValueError: no such target")
    kids.supervise(0.0)  # type: ignore[attr-defined]
    assert said == [
        ("process_exit", "agent/3", {"code": 1, "pid": 4242, "why": "ValueError: no such target"})
    ]


@pytest.mark.parametrize("last", ["RuntimeError: can't start new thread",
                                  "zenoh: Resource temporarily unavailable (os error 11)"])  # fmt: skip
def test_a_child_that_met_the_process_limit_ends_the_run_naming_it_and_the_limits(
    tmp_path: Path, last: str
) -> None:
    kids, said = ended_with(tmp_path, last)
    with pytest.raises(limits.SpawnError, match=r"agent3 could not run: .*limit of processes or threads"):
        kids.supervise(0.0)  # type: ignore[attr-defined]
    assert said[0][0] == "process_exit"  # said first, as any exit
