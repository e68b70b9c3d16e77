"""Every bad command line ends in one line naming what is wrong, never a traceback.

Each case runs `zswarm.cli.main(argv)` in this process (they all fail before
anything opens a session or starts a process), in a scratch directory that
holds the bad files below. The cases that must really start (a router that
cannot bind, a session Zenoh refuses to open) are integration tests
(tests/integration/test_cli_start_errors.py).
"""

from __future__ import annotations

import shlex
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from zswarm import cli

FILES: dict[str, bytes] = {
    "binary.toml": b"\x00\x01\x02\xff\xfe binary",
    "latin.toml": b'k = "\xff\xfe"\n',
    "empty.toml": b"",
    "bad.toml": b"k = = 3\n",
    "unknown.toml": b"neighbours = 3\n",
    "wrongtype.toml": b'k = "five"\n',
    "twotables.toml": b"[params]\nk = 2\n[other]\nx = 1\n",
    "results.jsonl": b'{"not": "a result"}\n',
    "badjson.json5": b'{ mode: "client",\n',
    "list.json5": b"[1, 2, 3]",
    "badvalue.json5": b'{ transport: { link: { tx: { lease: "abc" } } } }',
    "unknownkey.json5": b"{ nosuchkey: 3 }",
    "badmode.json5": b'{ mode: "banana" }',
    "connect5.json5": b"{ connect: 5 }",
    "binary.json5": b"\x00\x01\xff",
    "empty.json5": b"",
    "nodict.json5": b'{ transport: { auth: { usrpwd: { dictionary_file: "nodir/users.txt" } } } }',
    "afile": b"x",
}

C = "--connect tcp/127.0.0.1:1"  # a node's flags need an endpoint; nothing is opened

# (command line, exit code, what the message must name)
CASES: list[tuple[str, int, str]] = [
    # parameter files
    ("sim --config nope.toml", 2, "config file nope.toml: not found"),
    ("sim --config binary.toml", 2, "binary.toml: a binary file"),
    ("sim --config confdir", 2, "config file confdir: is a directory"),
    ("sim --config latin.toml", 2, "latin.toml: not UTF-8 text"),
    ("sim --config bad.toml", 2, "bad.toml is not valid TOML"),
    ("sim --config unknown.toml", 2, "unknown key(s) in unknown.toml: neighbours"),
    ("sim --config wrongtype.toml", 2, "k='five' is not allowed: an integer is needed"),
    ("sim --config twotables.toml", 2, "unknown key(s) in twotables.toml: other, params"),
    ("sim --config afile/x.toml", 2, "config file afile/x.toml: cannot be read"),
    ("sim --config ''", 2, "config file: an empty file name"),
    ("sim --config empty.toml --steps 0", 2, "steps=0"),
    ("up --config nope.toml", 2, "config file nope.toml: not found"),
    ("up --config binary.toml", 2, "binary.toml: a binary file"),
    (f"world --config confdir {C}", 2, "config file confdir: is a directory"),
    (f"agent --id 0 --config confdir {C}", 2, "config file confdir: is a directory"),
    (f"hub --config latin.toml {C}", 2, "latin.toml: not UTF-8 text"),
    (f"monitor --config bad.toml {C}", 2, "bad.toml is not valid TOML"),
    ("sweep --grid k=2 --config confdir --out s.jsonl", 2, "config file confdir: is a directory"),
    # parameter values
    ("sim --steps 0", 2, "steps=0"),
    ("sim --steps -5", 2, "steps=-5"),
    ("sim --agents 1", 2, "n_agents=1"),
    ("sim --agents 0", 2, "n_agents=0"),
    ("sim --agents 10", 2, "k=20 is not allowed: an integer in [1, N-1] = [1, 9]; set it with --k"),
    ("sim --agents 10 --k 12", 2, "k=12 is not allowed: an integer in [1, N-1] = [1, 9]"),
    ("sim --k 0", 2, "k=0"),
    ("sim --k 2.5", 2, "argument --k"),
    ("sim --arena -1", 2, "arena=-1.0"),
    ("sim --arena nan", 2, "arena=nan"),
    ("sim --v-agent inf", 2, "v_agent=inf"),
    ("sim --policy foo", 2, "argument --policy"),
    ("sim --seed -1", 2, "seed=-1"),
    # output paths
    ("sim --steps 100 --trace afile/t.jsonl", 1, "afile: exists and is not a directory"),
    ("sim --steps 100 --trace confdir", 1, "confdir: is a directory"),
    ("sim --steps 100000000 --trace big.jsonl", 2, "too long for --trace"),
    ("sweep --grid k=2 --out confdir", 1, "confdir: is a directory"),
    ("sweep --grid k=2 --out afile/x.jsonl", 1, "afile: exists and is not a directory"),
    ("sweep --grid k=2 --out results.jsonl", 2, "results.jsonl holds a line that is not a zswarm result"),
    ("up --run-dir afile/run --agents 3 --k 2", 1, "afile/run: a part of this path is a file"),
    ("up --run-dir afile --agents 3 --k 2", 1, "afile: exists and is not a directory"),
    (f"world --checkpoint /proc/x/y {C}", 2, "--checkpoint /proc/x/y: the directory /proc/x does not exist"),
    (
        f"world --summary /proc/x/s.json {C}",
        2,
        "--summary /proc/x/s.json: the directory /proc/x does not exist",
    ),
    (f"world --summary confdir {C}", 2, "--summary confdir: is a directory, not a file"),
    (f"world --summary afile/s.json {C}", 2, "--summary afile/s.json: afile is a file, not a directory"),
    (f"world --checkpoint /proc/self/w.ckpt {C}", 2, "no file can be written in /proc/self"),
    (f"agent --id 0 --connect-timeout nan {C}", 2, "--connect-timeout=nan is not allowed"),
    (f"topic list --connect-timeout 0 {C}", 2, "--connect-timeout=0.0 is not allowed"),
    ("fault . kill agent/1 --connect-timeout -1", 2, "--connect-timeout=-1.0 is not allowed"),
    (f"monitor --log confdir {C}", 1, "confdir: is a directory"),
    (f"monitor --log afile/x.jsonl {C}", 1, "afile: exists and is not a directory"),
    ("reproduce --out afile/x --quick --allow-dirty --report-only", 1, "afile/x: a part of this path"),
    ("acl --agents 3 --out afile", 1, "afile: exists and is not a directory"),
    ("acl --agents 3 --out afile/sub", 1, "afile/sub: a part of this path is a file"),
    # sweep grids
    ("sweep --grid k=5:2 --out s.jsonl", 2, "grid axis 'k=5:2': the range is empty"),
    (
        "sweep --grid k=5:5:0 --out s.jsonl",
        2,
        "grid axis 'k=5:5:0': a range is a:b or a:b:step with step > 0",
    ),
    ("sweep --grid k=1:5:-1 --out s.jsonl", 2, "grid axis 'k=1:5:-1'"),
    ("sweep --grid k=1:2:3:4 --out s.jsonl", 2, "grid axis 'k=1:2:3:4'"),
    ("sweep --grid k=1.5:3 --out s.jsonl", 2, "a range a:b[:step] takes integers"),
    ("sweep --grid nosuch=1,2 --out s.jsonl", 2, "grid axis 'nosuch' is not a parameter"),
    ("sweep --grid seed=1,2 --out s.jsonl", 2, "grid axis 'seed' is not a parameter"),
    ("sweep --grid k=a,b --out s.jsonl", 2, "k='a' is not allowed: an integer is needed"),
    ("sweep --grid k=2,,3 --out s.jsonl", 2, "k='' is not allowed"),
    ("sweep --grid k=2,3 --grid k=4 --out s.jsonl", 2, "a grid axis is given twice: k, k"),
    ("sweep --grid k= --out s.jsonl", 2, "grid axis 'k=' is not of the form"),
    ("sweep --grid k --out s.jsonl", 2, "grid axis 'k' is not of the form"),
    ("sweep --grid k=60 --out s.jsonl", 2, "k=60"),
    ("sweep --grid policy=evasive,foo --out s.jsonl", 2, "policy='foo'"),
    ("sweep --grid k=2 --seeds 0 --out s.jsonl", 2, "seeds=0"),
    ("sweep --grid k=2 --seeds -1 --out s.jsonl", 2, "seeds=-1"),
    ("sweep --grid k=2 --workers 0 --out s.jsonl", 2, "workers=0"),
    # run flags
    ("up --ticks 0", 2, "steps=0"),
    ("up --ticks -1", 2, "steps=-1"),
    ("up --agents 0", 2, "n_agents=0"),
    ("up --rate 0", 2, "--rate=0.0"),
    ("up --rate -2", 2, "--rate=-2.0"),
    ("up --deadline 0", 2, "--deadline=0.0"),
    ("up --start-timeout -1", 2, "--start-timeout=-1.0"),
    (f"world --rate 0 {C}", 2, "--rate=0.0"),
    (f"world --wait-agents -1 {C}", 2, "--wait-agents=-1"),
    (f"agent --id -1 {C}", 2, "--id=-1"),
    (f"agent --id 50 {C}", 2, "--id=50"),
    (f"agent --id 0 --stats-period -1 {C}", 2, "--stats-period=-1.0"),
    ("reproduce --workers 0", 2, "workers=0"),
    ("reproduce --ks 1,x", 2, "argument --ks"),
    ("reproduce --steps 0 --quick --allow-dirty --report-only", 2, "steps=0"),
    ("reproduce --seeds 0 --quick --allow-dirty --report-only", 2, "seeds=0"),
    ("reproduce --ks 0 --quick --allow-dirty --report-only", 2, "ks must lie in"),
    ("reproduce --ks '' --quick --allow-dirty --report-only", 2, "ks is empty"),
    ("acl --agents 0 --out acl", 2, "n_agents=0"),
    ("acl --agents -2 --out acl", 2, "n_agents=-2"),
    # swarm ids, leases, endpoints
    ("up --swarm a/b", 2, "swarm id 'a/b'"),
    ("up --swarm ''", 2, "swarm id ''"),
    ("up --swarm '*'", 2, "swarm id '*'"),
    ("router --swarm a/b", 2, "swarm id 'a/b'"),
    ("acl --agents 3 --swarm a/b --out acl", 2, "swarm id 'a/b'"),
    ("up --lease-ms 5", 2, "--lease-ms=5"),
    (f"hub --lease-ms 0 {C}", 2, "--lease-ms=0"),
    ("up --connect nonsense", 2, "--connect 'nonsense' is not an endpoint"),
    ("up --listen nonsense", 2, "--listen 'nonsense' is not an endpoint"),
    ("up --listen tcp/127.0.0.1", 2, "--listen 'tcp/127.0.0.1': the address is not HOST:PORT"),
    ("world --connect tcp/notanaddress", 2, "'tcp/notanaddress': the address is not HOST:PORT"),
    ("world --connect tcp/127.0.0.1:99999", 2, "port 99999 is not in [1, 65535]"),
    ("world --connect tcp/127.0.0.1:0", 2, "port 0 is not in [1, 65535]"),
    ("world --connect foo/127.0.0.1:7447", 2, "unknown protocol 'foo'"),
    ("agent --id 0 --connect tcp/:7447", 2, "'tcp/:7447': the address is not HOST:PORT"),
    ("router --listen tcp/127.0.0.1:80X", 2, "'tcp/127.0.0.1:80X': the address is not HOST:PORT"),
    ("router --listen tcp/127.0.0.1:99999", 2, "port 99999 is not in [0 (any free port), 65535]"),
    ("router --listen nonsense", 2, "--listen 'nonsense' is not an endpoint"),
    ("router --listen foo/127.0.0.1:7447", 2, "unknown protocol 'foo'"),
    # Zenoh config files
    (f"world --zenoh-config nope.json5 {C}", 2, "--zenoh-config nope.json5: not found"),
    (f"world --zenoh-config confdir {C}", 2, "--zenoh-config confdir: is a directory"),
    (f"world --zenoh-config badjson.json5 {C}", 2, "badjson.json5: Zenoh refuses it: line 2, column 1"),
    (f"world --zenoh-config list.json5 {C}", 2, "list.json5: Zenoh refuses it (a JSON5 object"),
    (
        f"world --zenoh-config badvalue.json5 {C}",
        2,
        "badvalue.json5: Zenoh refuses it: line 1, column 37: error parsing number",
    ),
    (f"world --zenoh-config unknownkey.json5 {C}", 2, "unknown field `nosuchkey`"),
    (f"world --zenoh-config badmode.json5 {C}", 2, "unknown variant `banana`"),
    (
        f"world --zenoh-config connect5.json5 {C}",
        2,
        "connect5.json5: Zenoh refuses it: line 1, column 12: invalid type",
    ),
    (f"world --zenoh-config binary.json5 {C}", 2, "binary.json5: a binary file"),
    (f"world --zenoh-config empty.json5 {C}", 2, "empty.json5: the file is empty"),
    (f"agent --id 0 --zenoh-config badjson.json5 {C}", 2, "badjson.json5: Zenoh refuses it"),
    (f"hub --zenoh-config badvalue.json5 {C}", 2, "badvalue.json5: Zenoh refuses it"),
    (f"monitor --zenoh-config list.json5 {C}", 2, "list.json5: Zenoh refuses it"),
    ("router --zenoh-config nope.json5", 2, "--zenoh-config nope.json5: not found"),
    ("router --zenoh-config badjson.json5", 2, "badjson.json5: Zenoh refuses it"),
    ("router --zenoh-config confdir", 2, "--zenoh-config confdir: is a directory"),
    # the command itself
    ("", 2, "the following arguments are required: command"),
    ("nosuch", 2, "invalid choice: 'nosuch'"),
]


class Started(Exception):
    """Raised where a command that should have refused its command line starts."""


@pytest.fixture
def nothing_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    """A command that wrongly gets as far as a session or a child process fails its
    case at once instead of serving forever inside the test process."""
    import zenoh

    from zswarm.launch import supervise
    from zswarm.repro import command

    def refuse(*args: object, **kwargs: object) -> None:
        raise Started("a Zenoh session or a process was started")

    monkeypatch.setattr(zenoh, "open", refuse)
    monkeypatch.setattr(supervise.Children, "start", refuse)
    # The checkout's state (git) is not what a bad command line is about.
    monkeypatch.setattr(command, "code_state", lambda: ("git 0000000", False))


@pytest.fixture(autouse=True)
def bounded() -> Iterator[None]:
    """A simulation that wrongly starts fails its case after a minute."""

    def expire(signum: int, frame: object) -> None:
        raise TimeoutError("the command started instead of refusing its command line")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for name, data in FILES.items():
        (tmp_path / name).write_bytes(data)
    (tmp_path / "confdir").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize(("line", "code", "needle"), CASES, ids=[c[0] or "(nothing)" for c in CASES])
def test_bad_command_line(
    scratch: Path, nothing_starts: None, capsys: pytest.CaptureFixture[str], line: str, code: int, needle: str
) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(shlex.split(line))
    err = capsys.readouterr().err
    assert stop.value.code == code, err
    assert "Traceback" not in err
    # argparse prints its usage first; the message is the last line, and one line
    last = err.rstrip("\n").splitlines()[-1]
    command = shlex.split(line)[0] if line else ""
    prog = f"zswarm {command}" if command in cli.COMMANDS else "zswarm"
    assert last.startswith(f"{prog}: error: "), err
    assert needle in last, err


def test_a_bug_still_shows_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    from zswarm.sim import commands

    def broken(args: object) -> int:
        raise KeyError("a bug, not the user's doing")

    monkeypatch.setattr(commands.sim, "run", staticmethod(broken))
    with pytest.raises(KeyError):
        cli.main(["sim"])


def test_a_command_started_with_sigint_ignored_takes_it_back(capsys: pytest.CaptureFixture[str]) -> None:
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job inherits it
    try:
        assert cli.main(["sim", "--agents", "3", "--k", "1", "--steps", "2", "--json"]) == 0
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    capsys.readouterr()
