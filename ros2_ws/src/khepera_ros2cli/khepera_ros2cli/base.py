"""What every `ros2` verb of this package shares: its errors, its hidden node, printing,
and discovery (ros2cli's --spin-time)."""

from __future__ import annotations

import signal

USAGE_EXIT = 2
SIGTERM_EXIT = signal.SIGTERM  # ros2cli returns the signal's number when SIGTERM ends a verb


class CliError(RuntimeError):
    """Ends the command with this one-line message and exit code 1."""


class UsageError(CliError):
    """Bad input on the command line: this one-line message and exit code 2."""


def _cli(name):
    from .graph import CliNode

    return CliNode(name)


def _print(text=""):
    print(text, flush=True)


def _discover(cli, args, snapshot, until=None, minimum=None):
    """What snapshot() returns once discovery is done: after exactly --spin-time seconds
    where given (ros2cli's option), else once `until()` holds (at most the discovery
    limit) and the graph has settled."""
    from .graph import DISCOVERY_MAX_S, DISCOVERY_MIN_S

    if getattr(args, "spin_time", None) is not None:
        return cli.settle(snapshot, spin_time=args.spin_time)
    if until is not None:
        cli.wait_until(until, DISCOVERY_MAX_S)
    return cli.settle(snapshot, minimum=DISCOVERY_MIN_S if minimum is None else minimum)
