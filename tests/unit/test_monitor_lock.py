"""One writer per log (`monitor_node.LogLock`): an exclusive lock on the log
file itself, refused to a second holder with the first one named."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from zswarm.net.monitor_node import LogLock


def test_the_lock_is_refused_while_held_names_its_holder_and_is_free_once_closed(tmp_path: Path) -> None:
    path = tmp_path / "monitor.jsonl"
    with path.open("ab") as first:
        assert LogLock(path, first).take()
        # flock locks belong to an open file: a second open of the file, even in this process, is refused.
        with path.open("ab") as second:
            other = LogLock(path, second)
            assert not other.take()
            said = str(other.refused())
            assert f"the log {path} is being written by another monitor: pid {os.getpid()} on host " \
                   f"{socket.gethostname()} (since " in said  # fmt: skip
            assert "--standby" in said
    with path.open("ab") as third:
        assert LogLock(path, third).take(), "closing the file released the lock"


def test_a_link_to_the_log_is_the_same_log(tmp_path: Path) -> None:
    path = tmp_path / "monitor.jsonl"
    link = tmp_path / "link.jsonl"
    path.touch()
    os.symlink(path, link)
    with path.open("ab") as first, link.open("ab") as second:
        assert LogLock(path, first).take()
        other = LogLock(link, second)
        assert not other.take()
        assert f"pid {os.getpid()}" in other.holder()


def test_a_holder_that_left_no_note_is_said_to_be_unknown(tmp_path: Path) -> None:
    path = tmp_path / "monitor.jsonl"
    path.touch()
    (tmp_path / "monitor.jsonl.lock").write_text("not json")
    with path.open("ab") as f:
        assert "left no monitor.jsonl.lock" in LogLock(path, f).holder()
