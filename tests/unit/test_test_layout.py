"""The watch that keeps unit and parity tests free of processes and sessions
(tests/conftest.py) sees what it must, and only while it watches."""

from __future__ import annotations

import sys

from helpers import ProcessWatch


def test_the_watch_notes_a_process_only_while_watching(unwatched: None) -> None:
    watch = ProcessWatch()
    watch.install()
    # An audit event as subprocess.Popen raises it, without starting anything.
    sys.audit("subprocess.Popen", "/bin/true", ["/bin/true", "--flag"], None, None)
    with watch.watching() as started:
        sys.audit("subprocess.Popen", "/bin/true", ["/bin/true", "--flag"], None, None)
        sys.audit("os.fork")
        sys.audit("os.fork")  # the same thing twice is named once
        sys.audit("open", "a-file", "r", 0)  # not a process
    assert started == ["a process (/bin/true --flag)", "a process (os.fork)"]
    sys.audit("os.fork")
    assert started == ["a process (/bin/true --flag)", "a process (os.fork)"], "noted after the watch"
