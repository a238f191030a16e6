"""Checking a command's output paths before it computes anything (pure stdlib).

Every lbd_recorder command that writes files checks all of them first, so a bad path costs
nothing and a result is never lost after the work: an output must not be one of the
command's inputs (nor lie inside an input bag folder, nor hold one), must not exist unless
overwriting was asked for (and then must be a file, never a folder), must differ from the
command's other outputs, and its folder must exist or be creatable (the nearest existing
folder above it writable, nothing on the way that is not a folder). Folders are created
only when the result is written.
"""

from __future__ import annotations

import os
import pathlib


class OutputError(ValueError):
    """An output path that can't or must not be written; the message names it."""


def _inside(path: pathlib.Path, folder: pathlib.Path) -> bool:
    return path == folder or folder in path.parents


def check_output(path, inputs=(), overwrite: bool = False, label: str = "output") -> pathlib.Path:
    """The resolved `path` when it may be written; OutputError (one line) when not."""
    given = pathlib.Path(path)
    out = given.resolve()
    for src in inputs:
        src = pathlib.Path(src).resolve()
        if _inside(out, src) or _inside(src, out):
            raise OutputError(f"{label} {given} is the input {src} or lies inside it; refusing to write it")
    if given.exists() or given.is_symlink():
        if not overwrite:
            raise OutputError(f"{label} {given} exists already (pass --overwrite to replace it)")
        if out.is_dir():
            raise OutputError(f"{label} {given} is a folder; refusing to replace it")
        if not os.access(out, os.W_OK):
            raise OutputError(f"{label} {given} can't be replaced: not writable")
        return out
    above = out.parent
    while not above.exists():
        above = above.parent
    if not above.is_dir():
        raise OutputError(f"{label} {given}: {above} is not a folder")
    if not os.access(above, os.W_OK | os.X_OK):
        raise OutputError(f"{label} {given}: {above} is not writable")
    return out


def check_outputs(paths: dict, inputs=(), overwrite: bool = False) -> dict:
    """check_output for each {label: path}, and no two the same; {label: resolved path}."""
    seen, out = {}, {}
    for label, path in paths.items():
        resolved = check_output(path, inputs, overwrite, label)
        if resolved in seen:
            raise OutputError(f"{label} {path} is also the {seen[resolved]}")
        seen[resolved], out[label] = label, resolved
    return out
