"""The repository's docs and comments stand alone: nothing cites a document that a clone
does not have, nor an issue of the project's tracker by number.

Facts that code and READMEs rely on live in the repository (`doc/` at the root: the robot,
the ROS wheels, the thesis' parameters, the simulator's fidelity; `doc/` folders of the
packages) and are cited by relative path. Checked on every tracked text file outside
`results/` (run outputs, as they came out). A part of the tree that is still to be
cleaned is a PENDING case: a strict xfail, so its test fails (XPASS) once it is clean
and the entry must go.
"""

from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Run outputs are kept as they came out.
EXCLUDED = ("results/",)

# Parts still to be cleaned: (prefix, what they still hold).
PENDING_OUTSIDE_DOCS: dict[str, str] = {}  # none now
PENDING_ISSUE_NUMBERS: dict[str, str] = {}

# A folder beside the checkout, or one of its upper-case notes.
OUTSIDE_FOLDER = re.compile(r"\.\./shared|\bshared[/][A-Z][A-Z0-9_]*\.md")
# Any upper-case .md name (README.md, ...): it must be the name of a file in the repository.
UPPER_MD = re.compile(r"\b([A-Z][A-Z0-9_]*\.md)\b")
# An issue, or several, by number, with or without '#', or a '#' number in brackets.
ISSUE_NUMBER = re.compile(r"\b[Ii]ssues?\s+#?\d+|(?:\(|\bsee\s+)#\d+\b")


def _tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [p for p in out.decode().split("\0") if p]


def _text_files() -> dict[str, str]:
    texts = {}
    for rel in _tracked_files():
        if rel.startswith(EXCLUDED):
            continue
        path = ROOT / rel
        if not path.is_file():  # deleted in the working tree
            continue
        data = path.read_bytes()
        if b"\0" in data:  # binary (model files, images)
            continue
        texts[rel] = data.decode("utf-8", errors="replace")
    return texts


def _in(rel: str, prefixes) -> bool:
    return any(rel == p or rel.startswith(p) for p in prefixes)


def _outside_docs(texts: dict[str, str], names: set[str]) -> list[str]:
    found = []
    for rel, text in texts.items():
        for n, line in enumerate(text.splitlines(), 1):
            hits = [m.group(0) for m in OUTSIDE_FOLDER.finditer(line)]
            hits += [m.group(1) for m in UPPER_MD.finditer(line) if m.group(1) not in names]
            if hits:
                found.append(f"{rel}:{n}: {', '.join(hits)}")
    return found


def _issue_numbers(texts: dict[str, str]) -> list[str]:
    return [
        f"{rel}:{n}: {m.group(0)}"
        for rel, text in texts.items()
        for n, line in enumerate(text.splitlines(), 1)
        for m in ISSUE_NUMBER.finditer(line)
    ]


def _select(texts: dict[str, str], part: str | None, pending) -> dict[str, str]:
    """The files of one pending part, or (part None) every file outside the pending parts."""
    if part is None:
        return {r: t for r, t in texts.items() if not _in(r, pending)}
    return {r: t for r, t in texts.items() if _in(r, (part,))}


def _cases(pending: dict[str, str]):
    yield pytest.param(None, id="repository")
    for part, why in pending.items():
        yield pytest.param(part, id=part.rstrip("/"), marks=pytest.mark.xfail(strict=True, reason=f"pending: {why}"))


@pytest.fixture(scope="module")
def texts():
    return _text_files()


@pytest.mark.parametrize("part", list(_cases(PENDING_OUTSIDE_DOCS)))
def test_no_document_outside_the_repository_is_cited(texts, part):
    names = {pathlib.PurePosixPath(r).name for r in _tracked_files()}
    found = _outside_docs(_select(texts, part, PENDING_OUTSIDE_DOCS), names)
    assert not found, "cited but not in the repository (bring the fact into doc/ and cite that):\n" + "\n".join(found)


@pytest.mark.parametrize("part", list(_cases(PENDING_ISSUE_NUMBERS)))
def test_no_issue_is_cited_by_number(texts, part):
    found = _issue_numbers(_select(texts, part, PENDING_ISSUE_NUMBERS))
    assert not found, "an issue cited by number (say what the thing is instead):\n" + "\n".join(found)


def test_the_checks_catch_what_they_are_for():
    # The bad lines are joined at run time (a join is not folded into one constant), so that
    # neither this file nor its compiled form holds them.
    j = "".join
    names = {"README.md"}
    bad = {
        "a.py": j(("# see ../", "shared", "/X", ".md\n")),
        "b.md": j(("facts in shared", "/KHEPERA", ".md\n")),
        "c.py": j(("(PROTOCOLS", ".md §1.5)\n")),
        "d.py": j(('"""timings (project issue ', '21)."""\n')),
        "e.md": j(("goals of issues ", "7 and 8\n")),
        "f.md": j(("(#", "12)\n")),
    }
    good = {
        "g.md": "see [README.md](README.md), doc/thesis.md and a shared section (`/**:`)\n",
        "h.py": "assert out.startswith('publishing #1: khepera_msgs.msg.WheelSpeeds(')\n",
        "i.py": "colour = '#ff0000'  # the issue's goal, on the shared machine\n",
    }
    assert len(_outside_docs(bad, names)) == 3 and not _outside_docs(good, names)
    assert len(_issue_numbers(bad)) == 3 and not _issue_numbers(good)
