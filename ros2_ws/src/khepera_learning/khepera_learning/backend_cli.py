"""The `--backend` option of the experiment commands, in one place.

    from khepera_learning.backend_cli import add_backend_argument, backend_from_args
    add_backend_argument(parser)            # --backend local | local:N | ray | ray:ADDRESS
    backend = backend_from_args(args)       # None for the default (the campaign's local backend)

A malformed spec is an argparse error (one line, exit 2) before any work starts. Ray is imported
only when a Ray backend starts, so commands that never ask for it run without Ray installed.
"""
from __future__ import annotations

import argparse
from typing import Optional, Tuple

BACKEND_HELP = ("where the campaign's runs execute: local (this machine, all cores; the "
                "default), local:N (N worker processes, 1 = in this process), ray (a Ray "
                "started on this machine for the run), ray:auto (the cluster `ray start` "
                "started on this machine), ray:HOST:PORT (the cluster whose head is at "
                "HOST:PORT, the port of `ray start --head --port`)")


def parse_backend_spec(spec: str) -> Tuple[str, Optional[str]]:
    """'local' -> ('local', None), 'local:4' -> ('local', '4'), 'ray' -> ('ray', None),
    'ray:auto' / 'ray:HOST:PORT' -> ('ray', address). ValueError naming the problem."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError("empty backend spec (local, local:N, ray, ray:ADDRESS)")
    kind, sep, arg = spec.strip().partition(":")
    if kind not in ("local", "ray"):
        raise ValueError(f"unknown backend {kind!r} in {spec!r} (local, local:N, ray, ray:ADDRESS)")
    if not sep:
        return kind, None
    if kind == "local":
        if not arg.isdigit() or int(arg) < 1:
            raise ValueError(f"local:N needs a worker count >= 1, got {spec!r}")
        return kind, arg
    if arg == "auto":
        return kind, arg
    host, sep, port = arg.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"ray:ADDRESS needs 'auto' or HOST:PORT (the head's port), got {spec!r}")
    return kind, arg


def _spec_type(text: str) -> str:
    try:
        parse_backend_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def add_backend_argument(parser: argparse.ArgumentParser, default: Optional[str] = None,
                         flag: str = "--backend") -> argparse.Action:
    """Add the --backend option (validated as it is parsed)."""
    return parser.add_argument(flag, type=_spec_type, default=default, metavar="SPEC",
                               help=BACKEND_HELP)


def backend_from_spec(spec: Optional[str]):
    """A backend object for a spec (None -> None: the campaign's default local backend)."""
    if spec is None:
        return None
    parse_backend_spec(spec)
    from .backends import get_backend  # noqa: PLC0415 (LEARN's factory; lazy for Ray)
    return get_backend(spec.strip())


def backend_from_args(args: argparse.Namespace, dest: str = "backend"):
    return backend_from_spec(getattr(args, dest, None))


def ray_backend_from_spec(spec: str, **kwargs):
    """RayBackend for 'ray' / 'ray:ADDRESS' (what get_backend uses for the ray specs)."""
    kind, arg = parse_backend_spec(spec)
    if kind != "ray":
        raise ValueError(f"not a Ray backend spec: {spec!r}")
    from .ray_backend import RayBackend  # noqa: PLC0415
    return RayBackend(address=arg, **kwargs)
