"""The `--backend` option of the experiment commands, in one place.

    from khepera_learning.backend_cli import add_backend_argument, backend_from_args
    add_backend_argument(parser)            # --backend local | local:N | ray | ray:ADDRESS
    args = parser.parse_args()
    check_backend_args(parser, args)        # a ray:HOST:PORT head that does not answer -> exit 2
    backend = backend_from_args(args)       # None for the default (the campaign's local backend)

A malformed spec is an argparse error (one line, exit 2) before any work starts; so is a
ray:HOST:PORT whose host cannot be resolved or where nothing answers a plain TCP connect
(check_backend_spec). Ray is imported only when a Ray backend starts, so commands that never
ask for it run without Ray installed.
"""

from __future__ import annotations

import argparse
from typing import Optional, Tuple

BACKEND_HELP = (
    "where the campaign's runs execute: local (this machine, all cores; the "
    "default), local:N (N worker processes, 1 = in this process), ray (a Ray "
    "started on this machine for the run), ray:auto (the cluster `ray start` "
    "started on this machine), ray:HOST:PORT (the cluster whose head is at "
    "HOST:PORT, the port of `ray start --head --port`)"
)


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
    from .ray_backend import split_address  # noqa: PLC0415 (stdlib only: Ray is not imported)

    try:
        split_address(arg)
    except ValueError:
        raise ValueError(
            f"{spec!r}: cannot parse the Ray address {arg!r}: ray:ADDRESS needs 'auto' or "
            f"HOST:PORT (the port of `ray start --head --port`)"
        ) from None
    return kind, arg


def check_backend_spec(spec: Optional[str], timeout_s: Optional[float] = None) -> None:
    """parse_backend_spec, then for ray:HOST:PORT a plain TCP connect to the head (bounded by
    timeout_s, default ray_backend.PROBE_TIMEOUT_S): ValueError naming the address and what
    failed (cannot parse, cannot resolve host, connection refused, timed out). Nothing is started."""
    if spec is None:
        return
    kind, arg = parse_backend_spec(spec)
    if kind != "ray" or arg in (None, "auto"):
        return
    from .ray_backend import PROBE_TIMEOUT_S, head_unreachable  # noqa: PLC0415 (stdlib only)

    reason = head_unreachable(arg, PROBE_TIMEOUT_S if timeout_s is None else timeout_s)
    if reason is not None:
        raise ValueError(f"--backend {spec.strip()}: {reason}")


def check_backend_args(parser: argparse.ArgumentParser, args: argparse.Namespace, dest: str = "backend") -> None:
    """check_backend_spec on a parsed --backend; a failure is parser.error (one line, exit 2)."""
    try:
        check_backend_spec(getattr(args, dest, None))
    except ValueError as exc:
        parser.error(str(exc))


def _spec_type(text: str) -> str:
    try:
        parse_backend_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def add_backend_argument(
    parser: argparse.ArgumentParser, default: Optional[str] = None, flag: str = "--backend"
) -> argparse.Action:
    """Add the --backend option (validated as it is parsed)."""
    return parser.add_argument(flag, type=_spec_type, default=default, metavar="SPEC", help=BACKEND_HELP)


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
