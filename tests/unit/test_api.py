"""The package's public face: its version, its top-level names, and an import that costs nothing."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import zswarm


def test_version_is_the_installed_distributions() -> None:
    assert zswarm.__version__ == importlib.metadata.version("zswarm")


def test_every_public_name_resolves_to_its_object() -> None:
    from zswarm.core import NUMERICS_VERSION
    from zswarm.net import transport
    from zswarm.params import ParamError, Params
    from zswarm.sim.runner import RunResult, run_one

    expected = {
        "Params": Params,
        "ParamError": ParamError,
        "run_one": run_one,
        "RunResult": RunResult,
        "NUMERICS_VERSION": NUMERICS_VERSION,
        "Transport": transport.Transport,
        "TransportFactory": transport.TransportFactory,
        "QoS": transport.QoS,
        "Publisher": transport.Publisher,
        "Closeable": transport.Closeable,
    }
    assert set(zswarm.__all__) == {"__version__", *expected}
    for name, obj in expected.items():
        assert getattr(zswarm, name) is obj
    assert sorted(dir(zswarm)) == sorted(zswarm.__all__)


def test_the_testing_modules_public_names_are_pinned() -> None:
    from zswarm import testing
    from zswarm.net import hardware_swarm, memory_swarm, transport

    helpers = {"EMPTY", "free_port", "state", "obs", "cmd", "roster", "bundle", "tick", "event"}
    runtime = {
        "MemoryBus": transport.MemoryBus,
        "MemoryTransport": transport.MemoryTransport,
        "ThreadedBus": transport.ThreadedBus,
        "MemorySwarm": memory_swarm.MemorySwarm,
        "HardwareMemorySwarm": hardware_swarm.HardwareMemorySwarm,
        "FakeClock": memory_swarm.FakeClock,
    }
    assert set(testing.__all__) == helpers | set(runtime)
    assert sorted(testing.__all__) == testing.__all__, "kept sorted, so that a new name is seen"
    for name, obj in runtime.items():
        assert getattr(testing, name) is obj  # the runtime's own, not a copy
    defined = {n for n, v in vars(testing).items() if getattr(v, "__module__", None) == testing.__name__}
    assert {n for n in defined if not n.startswith("_")} <= set(testing.__all__), "a function left out"


def test_an_unknown_name_is_an_attribute_error_that_names_it() -> None:
    try:
        zswarm.no_such_thing  # noqa: B018
    except AttributeError as exc:
        assert "no_such_thing" in str(exc)
    else:
        raise AssertionError("zswarm.no_such_thing resolved")


def test_the_package_is_marked_typed() -> None:
    assert (Path(zswarm.__file__).parent / "py.typed").is_file()
