"""A command that must really start before it can fail (a router that
cannot bind, a session Zenoh refuses to open) still ends in one line naming
what is wrong, never a traceback. Each runs as a process of its own, ended
by its pid."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture
def scratch(tmp_path: Path) -> Path:
    """The commands' working directory, with a Zenoh config naming a missing password file."""
    (tmp_path / "nodict.json5").write_bytes(
        b'{ transport: { auth: { usrpwd: { dictionary_file: "nodir/users.txt" } } } }'
    )
    return tmp_path


def zswarm(args: list[str], cwd: Path, timeout: float = 60.0) -> tuple[int, str, str]:
    """Run `zswarm ARGS` to its end; ended by its pid if it outlives `timeout`."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "zswarm.cli", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


@pytest.fixture
def busy_port() -> Iterator[int]:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


def test_router_port_in_use(scratch: Path, busy_port: int) -> None:
    code, _, err = zswarm(["router", "--listen", f"tcp/127.0.0.1:{busy_port}"], scratch)
    assert code == 1 and "Traceback" not in err
    assert f"zswarm router: error: the router cannot start on tcp/127.0.0.1:{busy_port}: " in err
    assert "Address already in use" in err and ".rs:" not in err


def test_router_address_not_on_this_machine(scratch: Path) -> None:
    # 192.0.2.0/24 is reserved for documentation: never an address of this machine
    code, _, err = zswarm(["router", "--listen", "tcp/192.0.2.1:7447"], scratch)
    assert code == 1 and "Traceback" not in err
    assert "the router cannot start on tcp/192.0.2.1:7447: " in err
    assert "Cannot assign requested address" in err


def test_router_auth_file_missing(scratch: Path) -> None:
    args = ["router", "--listen", "tcp/127.0.0.1:0", "--zenoh-config", "nodict.json5"]
    code, _, err = zswarm(args, scratch)
    assert code == 1 and "Traceback" not in err
    assert "the router cannot start on tcp/127.0.0.1:0: " in err and "dictionary file" in err


def test_node_that_cannot_listen(scratch: Path) -> None:
    args = ["agent", "--id", "0", "--listen", "tcp/192.0.2.1:7447", "--connect", "tcp/127.0.0.1:1"]
    code, _, err = zswarm(args, scratch)
    assert code == 1 and "Traceback" not in err
    assert "zswarm agent: error: Zenoh: " in err and "tcp/192.0.2.1:7447" in err


def test_up_whose_router_cannot_bind(scratch: Path, busy_port: int) -> None:
    args = ["up", "--listen", f"tcp/127.0.0.1:{busy_port}", "--agents", "3", "--k", "2", "--run-dir", "run"]
    code, out, err = zswarm(args, scratch)
    assert code == 1 and "Traceback" not in out + err
    assert "zswarm up: error: the router did not start" in out and "router.log" in out
    assert "Address already in use" in out  # the router's own reason, quoted from its log
