"""The router's heap: glibc's malloc arenas capped before Zenoh's threads start.

Each thread that allocates while the others hold theirs gets an arena of its
own; a router's threads then grow several heaps as sessions come and go
(docs/runtime.md, "The router's memory"). `zconfig.limit_arenas` caps them;
glibc's own `malloc_info` counts them, in a child process so that this
one's allocator is left as it is.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys

import pytest

from zswarm.net import zconfig

pytestmark = pytest.mark.integration

CHILD = """
import ctypes, os, sys, tempfile, threading
from zswarm.net import zconfig
if sys.argv[1] == "cap":
    assert zconfig.limit_arenas(1, {})
together = threading.Barrier(4)
def allocate():
    held = [bytearray(100_000) for _ in range(20)]
    together.wait()  # every thread holds its allocations at once
threads = [threading.Thread(target=allocate) for _ in range(4)]
for t in threads: t.start()
for t in threads: t.join()
libc = ctypes.CDLL(None)
libc.fopen.restype = ctypes.c_void_p
fd, path = tempfile.mkstemp(); os.close(fd)
fp = ctypes.c_void_p(libc.fopen(path.encode(), b"w"))
libc.malloc_info(0, fp); libc.fclose(fp)
print(open(path).read().count("<heap nr=")); os.unlink(path)
"""


def glibc() -> bool:
    try:
        return hasattr(ctypes.CDLL(None), "malloc_info")
    except OSError:
        return False


def heaps(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip())


@pytest.mark.skipif(not glibc(), reason="glibc's arenas only")
def test_the_router_keeps_one_heap_where_threads_would_make_several() -> None:
    assert heaps("free") > 1  # else the test could not tell
    assert heaps("cap") == 1


def test_a_users_malloc_arena_max_is_left_to_glibc() -> None:
    assert zconfig.limit_arenas(1, {"MALLOC_ARENA_MAX": "4"}) is False
