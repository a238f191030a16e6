"""Where the experiment commands write, checked before any computing starts: a result is
never lost to an output path that fails at the end, and nothing of the user's is overwritten.

    out = check_out_folder(args.out)                      # absent (created later) or a folder
    check_not_inputs(out, ["table.md", "results.json"], {"--from": src / "results.json"})
    path = check_out_file(args.out, "--out", overwrite=args.force)

Each check raises OutputError (a ValueError: the commands print it as one line, exit 2)
naming the path and what is wrong. Nothing here creates anything: the command creates its
folders once every check has passed. An existing results folder is reused (a campaign folder
resumes); the files a command writes into it are its own names, so other files in it stay.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import Iterable, Mapping


class OutputError(ValueError):
    """An output path the command cannot or must not write."""


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_creatable(path: Path, flag: str) -> None:
    """path does not exist: its nearest existing ancestor must be a folder this user can
    write into (the missing folders between are created with it)."""
    base = _nearest_existing(path.absolute())
    if not base.is_dir():
        raise OutputError(f"{flag} {path}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {path}: cannot create it, {base} is not writable")


def check_out_folder(path, flag: str = "--out", must_exist: bool = False) -> Path:
    """A results folder: an existing folder this user can write into, or a path that can be
    created (must_exist: it has to be there already, e.g. to report on finished runs)."""
    p = Path(path)
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {p}: folder is not writable")
        return p
    if p.exists():
        raise OutputError(f"{flag} {p}: is a file, not a folder")
    if must_exist:
        raise OutputError(f"{flag} {p}: no such folder")
    _check_creatable(p, flag)
    return p


def check_out_file(path, flag: str = "--out", overwrite: bool = False, overwrite_flag: str = "--force") -> Path:
    """A file to write: not a folder; an existing file only with overwrite; else creatable."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{flag} {p}: is a folder, not a file")
    if p.exists() or p.is_symlink():
        if not overwrite:
            raise OutputError(f"{flag} {p}: exists; refusing to overwrite it (give {overwrite_flag} to replace it)")
        if not os.access(p, os.W_OK) or not os.access(p.parent.absolute(), os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {p}: not writable")
        return p
    _check_creatable(p, flag)
    return p


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_not_inputs(folder, names: Iterable[str], inputs: Mapping[str, object], flag: str = "--out") -> None:
    """None of the files the command writes (folder / name) is one of its inputs
    ({flag naming it: path or paths}): writing it would destroy what was read."""
    folder = Path(folder)
    targets = [folder / n for n in names]
    for in_flag, paths in inputs.items():
        if paths is None:
            continue
        for src in [paths] if isinstance(paths, (str, os.PathLike)) else paths:
            src = Path(src)
            for t in targets:
                if _same(t, src):
                    raise OutputError(
                        f"{flag} {folder}: would overwrite {t.name}, the input {src} given by "
                        f"{in_flag}; write the results elsewhere"
                    )


def one_line_errors(prog: str, *errors):
    """Decorator for a command's main(argv): OutputError, a campaign's CampaignError, a Ray
    backend's RayBackendError and the given error types -> `prog: message` on stderr, exit 2."""

    def wrap(fn):
        @functools.wraps(fn)
        def main(argv=None) -> int:
            from khepera_learning.campaign import CampaignError  # noqa: PLC0415
            from khepera_learning.ray_backend import RayBackendError  # noqa: PLC0415 (Ray not imported)

            try:
                return fn(argv)
            except (OutputError, CampaignError, RayBackendError, *errors) as exc:
                print(f"{prog}: {exc}", file=sys.stderr)
                return 2

        return main

    return wrap
