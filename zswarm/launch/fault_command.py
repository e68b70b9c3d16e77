"""`zswarm fault RUN_DIR ACTION TARGET ...`: a fault on a swarm running now.

This module owns the command's flags. It finds the `zswarm up` running in
RUN_DIR through its control endpoint (`control`), sends it the fault, and
prints what `up` did (`up` applies it as a planned fault and logs it as an
Event). The actions and examples are docs/faults.md, "Live faults":

    zswarm fault runs/x kill agent/3
    zswarm fault runs/x delay agent/4 --ms 100 --for 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from zswarm.faults.plan import ACTIONS
from zswarm.launch.control import ControlError, request
from zswarm.net import lifecycle
from zswarm.net.zconfig import TOOL_CONNECT_TIMEOUT
from zswarm.params import ParamError, StartError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="the run directory of a running zswarm up")
    parser.add_argument("action", choices=ACTIONS, help="what to do")
    parser.add_argument(
        "target", nargs="?",
        help='agent/<id>, agents:<ids>, fraction:<f>, world, monitor, hub or router (heal: optional)',
    )  # fmt: skip
    parser.add_argument("--for", dest="duration_s", type=float, metavar="S",
                        help="freeze, delay, loss, partition: undone after S seconds")  # fmt: skip
    parser.add_argument("--restart-after", dest="restart_after_s", type=float, metavar="S",
                        help="kill, stop: start it again after S seconds")  # fmt: skip
    parser.add_argument("--ms", type=float, help="delay: added delay each way, milliseconds")
    parser.add_argument("--jitter-ms", type=float, help="delay: jitter, milliseconds")
    parser.add_argument("--pct", type=float, help="loss: packet loss, percent")
    parser.add_argument(
        "--connect-timeout", type=float, default=TOOL_CONNECT_TIMEOUT, metavar="S",
        help=f"give up after S seconds without an answer from up (default {TOOL_CONNECT_TIMEOUT:g})",
    )  # fmt: skip


def request_body(args: argparse.Namespace) -> dict[str, Any]:
    """The fault as the fields of a plan entry ([[fault]], without its time)."""
    body: dict[str, Any] = {"action": args.action}
    if args.target is not None:
        body["target"] = args.target
    for name in ("duration_s", "restart_after_s", "ms", "jitter_ms", "pct"):
        value = getattr(args, name)
        if value is not None:
            body[name] = value
    return body


def run(args: argparse.Namespace) -> int:
    limit = args.connect_timeout
    if not 0.1 <= limit <= 3600:  # NaN too
        raise ParamError(f"--connect-timeout={limit} is not allowed: seconds in [0.1, 3600]")
    try:
        with lifecycle.Waiting("fault", "an answer from the zswarm up", [args.run_dir], limit):
            reply = request(Path(args.run_dir), request_body(args), timeout=limit)
    except ControlError as exc:
        raise ParamError(str(exc)) from None
    except TimeoutError:
        raise StartError(
            f"the zswarm up of {args.run_dir} did not answer within {limit:g} s (--connect-timeout):"
            " is it stopped (SIGSTOP) or stuck?"
        ) from None
    if not reply.get("ok"):
        raise ParamError(str(reply.get("error", "refused")))
    subjects = ", ".join(reply.get("subjects", [])) or "nothing (no such process running)"
    print(f"zswarm fault: {reply.get('action')} applied to {subjects}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="zswarm fault", description="apply a fault to a running swarm")
    configure(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except ParamError as exc:
        parser.exit(2, f"zswarm fault: error: {exc}\n")
    except StartError as exc:
        parser.exit(1, f"zswarm fault: error: {exc}\n")


if __name__ == "__main__":
    sys.exit(main())
