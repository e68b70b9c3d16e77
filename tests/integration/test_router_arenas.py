"""The router's heap: glibc's malloc arenas capped and its mapping threshold
fixed before Zenoh's threads start.

Each thread that allocates while the others hold theirs gets an arena of its
own; a router's threads then grow several heaps as sessions come and go, and
blocks under glibc's rising mapping threshold raise the heap's top among the
blocks that stay (docs/runtime.md, "The router's memory").
`zconfig.limit_arenas` caps the arenas, `zconfig.fix_mmap_threshold` maps
blocks from 32 KiB on apart where the heap would grow for them; glibc's own
`malloc_info` and `mallinfo2` count them, in a child process so that this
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


def glibc(function: str = "malloc_info") -> bool:
    try:
        return hasattr(ctypes.CDLL(None), function)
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
    assert zconfig.limit_arenas(1, {"GLIBC_TUNABLES": "glibc.malloc.arena_max=4"}) is False


MAPPED = """
import ctypes, sys
from zswarm.net import zconfig
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                               "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Info
if sys.argv[1] == "fixed":
    assert zconfig.fix_mmap_threshold(zconfig.ROUTER_MMAP_THRESHOLD, {})
before = libc.mallinfo2().hblks
blocks = [bytearray(48 * 1024) for _ in range(64)]  # a link's batch is up to 64 KiB
print(libc.mallinfo2().hblks - before)
"""


def mapped_blocks(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", MAPPED, mode], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip())


@pytest.mark.skipif(not glibc("mallinfo2"), reason="glibc's mallinfo2 (2.33 on)")
def test_the_routers_batch_sized_blocks_are_mapped_apart_from_the_heap() -> None:
    assert mapped_blocks("default") == 0  # glibc's own threshold (128 KiB) grows the heap for them
    # Mapped: all but the few the heap's free top already held (14 of 64 on Debian 12's glibc).
    assert mapped_blocks("fixed") >= 32


def test_a_users_mmap_threshold_is_left_to_glibc() -> None:
    assert zconfig.fix_mmap_threshold(32768, {"MALLOC_MMAP_THRESHOLD_": "65536"}) is False
    assert zconfig.fix_mmap_threshold(32768, {"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=65536"}) is False
