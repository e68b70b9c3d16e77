"""The doctor's report: one check a line, OK, WARN, FAIL or SKIP and a sentence."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Status(enum.Enum):
    OK = "OK"
    WARN = "WARN"
    FAIL = "FAIL"
    SKIP = "SKIP"


@dataclass(frozen=True)
class Check:
    status: Status
    name: str
    text: str

    def line(self) -> str:
        return f"{self.status.value:<4} {self.name}: {self.text}"

    def record(self) -> dict[str, str]:
        """The check as JSON data (`zswarm doctor --format json`)."""
        return {"status": self.status.value, "check": self.name, "text": self.text}


def ok(name: str, text: str) -> Check:
    return Check(Status.OK, name, text)


def warn(name: str, text: str) -> Check:
    return Check(Status.WARN, name, text)


def fail(name: str, text: str) -> Check:
    return Check(Status.FAIL, name, text)


def skip(name: str, text: str) -> Check:
    return Check(Status.SKIP, name, text)
