"""`--sched`: the scheduling policy a process gives its threads (lifecycle.apply_sched)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="Linux scheduling policies")

# Run in a child: the policy of the test process itself must not change.
PROBE = """
import argparse, os, sys, threading
from zswarm.net import lifecycle
start, sched = sys.argv[1], sys.argv[2]
os.sched_setscheduler(0, getattr(os, start), os.sched_param(0))
early = threading.Thread(target=threading.Event().wait, args=(5,), daemon=True)
early.start()  # a thread started before, like numpy's BLAS one
lifecycle.apply_sched(argparse.Namespace(sched=None if sched == "none" else sched))
later = threading.Thread(target=threading.Event().wait, args=(5,), daemon=True)
later.start()
print(sorted({os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}))
"""


@pytest.mark.parametrize(
    ("start", "sched", "want"),
    [
        ("SCHED_OTHER", "batch", "SCHED_BATCH"),
        ("SCHED_BATCH", "normal", "SCHED_OTHER"),  # an inherited batch policy is undone
        ("SCHED_IDLE", "normal", "SCHED_IDLE"),  # any other policy is left alone
        ("SCHED_BATCH", "none", "SCHED_BATCH"),  # a process without the flag changes nothing
    ],
)
def test_every_thread_gets_the_policy_asked_for(start: str, sched: str, want: str) -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, start, sched], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str([getattr(os, want)])
