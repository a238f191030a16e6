"""The experiment commands (ch3_*, ch4_*, ch5_*) never lose a result or a file of the user's:
every one of them runs, as a user runs it (`ros2 run khepera_experiments ...`, real files), in
a folder holding the user's files, and leaves each of those byte-identical and in place; where
they must not write (a file for a folder, an output that is an input, an existing controller
file, a backend that cannot work) they refuse with one line and exit 2 before computing, and
create nothing. Comb files that are binary or not UTF-8 are one line naming the file."""

import pathlib
import socket
import subprocess
from concurrent.futures import ThreadPoolExecutor
from importlib.metadata import entry_points

import pytest

# One Ray at a time: under pytest-xdist every test of a Ray-starting file runs in one worker
# (two Rays starting at once on two cores time out in their start-up).
pytestmark = pytest.mark.xdist_group("ray")

# The user's own files: in the results' parent folder and inside a results folder the
# command accepts as existing. Binary and text, one in a subfolder.
USER_FILES = {
    "notes.txt": b"my notes\n",
    "photo.jpg": bytes(range(256)) * 4,
    "project/thesis.tex": b"\\documentclass{article}\n",
    "project/data/run.csv": b"t,x\n0,1\n",
}
INSIDE_FILES = {"mine.md": b"# my own table\n", "keep/raw.bin": bytes(range(255, -1, -1))}

# Commands whose results (inputs of the others) are made first, in this order.
PRODUCERS = ("ch3_table31", "ch3_anticipation", "ch4_dagger", "ch4_table44", "ch5_evolve")
COMMANDS = PRODUCERS + (
    "ch3_table32",
    "ch3_goforward",
    "ch3_disturbed",
    "ch3_models",
    "ch3_sweep",
    "ch4_table43",
    "ch4_teacher",
    "ch4_models",
    "ch4_mpl",
    "ch5_eval",
    "ch5_table55",
    "ch5_kstudy",
    "ch5_nstudy",
    "ch5_counting",
    "ch5_gates",
    "ch5_chapter",
    "ch5_memory",
    "ch5_imitate",
)


def ros2_run(*args, cwd, timeout=600):
    return subprocess.run(
        ["ros2", "run", "khepera_experiments", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def ros2_runs(cases, cwd) -> list:
    """Several short commands [(name, args)], two at a time (the refusals are cheap but each
    process starts Python): their CompletedProcesses, in order."""
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda c: ros2_run(c[0], *c[1], cwd=cwd), cases))


def one_line_error(r, *words):
    """Exit code 2, no traceback, one line of stderr holding every word."""
    text = r.stdout + r.stderr
    assert r.returncode == 2, text
    assert "Traceback" not in text, text
    assert any(all(w in line for w in words) for line in r.stderr.splitlines()), text


def put(root, files):
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)


def changed(root, files) -> list:
    """The user's files that are gone or differ (an empty list: all in place, byte-identical)."""
    return [rel for rel, data in files.items() if not (root / rel).is_file() or (root / rel).read_bytes() != data]


def commands(home):
    """Each command with tiny settings: (args, its results folder or file, a file it writes)."""
    t31, am, ctrl = home / "ch3_table31", home / "ch3_anticipation", home / "ch5_evolve" / "c.npz"
    amf, bags = am / "anticipation_h0.npz", home / "ch4_dagger" / "bags"
    tiny5 = ["--runs", 1, "--budget", 12, "--popsize", 6, "--backend", "local:1"]
    return {
        "ch3_table31": (
            [
                "--hidden",
                0,
                "--runs",
                1,
                "--evals",
                20,
                "--popsize",
                10,
                "--steps",
                20,
                "--backend",
                "local:1",
                "--out",
                t31,
            ],
            t31,
            "table.md",
        ),
        "ch3_anticipation": (
            [
                "--hidden",
                0,
                "--reps",
                1,
                "--iterations",
                2,
                "--samples",
                40,
                "--train",
                30,
                "--backend",
                "local:1",
                "--out",
                am,
            ],
            am,
            "anticipation_h0.npz",
        ),
        "ch4_dagger": (
            [
                "--demos",
                2,
                "--demo-steps",
                20,
                "--runs",
                1,
                "--steps",
                20,
                "--eval-runs",
                1,
                "--ball-demos",
                0,
                "--repetitions",
                1,
                "--out",
                home / "ch4_dagger",
            ],
            home / "ch4_dagger",
            "report.md",
        ),
        "ch5_evolve": (["--out", ctrl, "--k", 2, "--n", 10, "--budget", 12, "--popsize", 6], ctrl.parent, "c.json"),
        "ch3_table32": (["--from", t31, "--runs", 2, "--steps", 20, "--out", home / "t32"], home / "t32", "table.md"),
        "ch3_goforward": (["--am", amf, "--runs", 1, "--steps", 20, "--out", home / "gf"], home / "gf", "table.md"),
        "ch3_disturbed": (
            ["--from", t31, "--am", amf, "--runs", 2, "--steps", 20, "--wheels", "left", "--out", home / "dist"],
            home / "dist",
            "table.md",
        ),
        "ch3_models": (
            ["--from", t31, "--am", amf, "--hidden", 0, "--dest", home / "models"],
            home / "models",
            "controller_h0.npz",
        ),
        "ch3_sweep": (
            [
                "--from",
                t31,
                "--am",
                amf,
                "--losses",
                -1,
                "--wear",
                "--wheels",
                "left",
                "--modes",
                "none",
                "--runs",
                2,
                "--steps",
                20,
                "--out",
                home / "sweep",
            ],
            home / "sweep",
            "table.md",
        ),
        "ch4_table43": (
            [
                "--bags",
                bags / "demo1",
                bags / "demo2",
                "--repetitions",
                1,
                "--iterations",
                2,
                "--runs",
                1,
                "--steps",
                10,
                "--out",
                home / "t43",
            ],
            home / "t43",
            "report.md",
        ),
        "ch4_table44": (
            [
                "--demos",
                1,
                "--demo-steps",
                20,
                "--repetitions",
                1,
                "--iterations",
                2,
                "--trials",
                1,
                "--time-limit",
                0.5,
                "--t45-reps",
                1,
                "--t45-time-limit",
                0.5,
                "--out",
                home / "t44",
            ],
            home / "t44",
            "report.md",
        ),
        "ch4_teacher": (
            [
                "--starts",
                1,
                "--time-limit",
                0.5,
                "--t45-reps",
                1,
                "--t45-time-limit",
                0.5,
                "--scenes",
                1,
                "--out",
                home / "teacher",
            ],
            home / "teacher",
            "table.md",
        ),
        "ch4_models": (
            ["--from", home / "t44", "--to", home / "shipped", "image_esn.npz"],
            home / "shipped",
            "image_esn.npz",
        ),
        "ch4_mpl": (
            ["--demos", 1, "--demo-steps", 30, "--repetitions", 1, "--out", home / "mpl"],
            home / "mpl",
            "report.md",
        ),
        "ch5_eval": (["--controller", ctrl, "--seeds", "0:2", "--out", home / "eval"], home / "eval", "result.json"),
        "ch5_table55": (["--out", home / "t55", "--cells", "esn-fd", "--k", 2, *tiny5], home / "t55", "table.md"),
        # the studies run the same campaign code as ch5_table55: their cheap path that writes
        "ch5_kstudy": (["--out", home / "ks", "--ks", 2, "--report-only"], home / "ks", "table.md"),
        "ch5_nstudy": (["--out", home / "ns", "--ns", 10, "--report-only"], home / "ns", "table.md"),
        "ch5_counting": (["--sizes", 10, "--reservoirs", 1, "--out", home / "cnt"], home / "cnt", "table.md"),
        "ch5_gates": (
            [
                "--test-combs",
                2,
                "--fresh-combs",
                2,
                "--gates",
                "count,reactive",
                "--threads",
                1,
                "--out",
                home / "gates",
            ],
            home / "gates",
            "gated2/table.md",
        ),
        # the chapter runs the same campaigns as ch5_table55 (tested there): its cheap path that writes
        "ch5_chapter": (
            ["--out", home / "chapter", "--report-only", "--comb", "gated"],
            home / "chapter",
            "table55/table.md",
        ),
        "ch5_memory": (["--train", 5, "--test", 2, "--reservoirs", 1, "--out", home / "mem"], home / "mem", "table.md"),
        "ch5_imitate": (
            ["--train", 5, "--test", 2, "--reservoirs", 1, "--rounds", 1, "--out", home / "imit"],
            home / "imit",
            "table.md",
        ),
    }


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """A user's folder: their files at the top, then the producers' results (each in a
    folder already holding the user's files), as {command: CompletedProcess}."""
    root = tmp_path_factory.mktemp("home")
    put(root, USER_FILES)
    table = commands(root)
    for _, folder, _ in table.values():
        put(folder, INSIDE_FILES)
    done = {name: ros2_run(name, *table[name][0], cwd=root) for name in PRODUCERS}
    return root, table, done


def test_the_list_holds_every_experiment_command():
    """A command added to khepera_experiments must be added here (and so be checked)."""
    installed = {e.name for e in entry_points(group="console_scripts") if e.module.startswith("khepera_experiments.")}
    assert installed == set(COMMANDS) == set(commands(pathlib.Path("/")))


@pytest.mark.parametrize("name", COMMANDS)
def test_every_experiment_command_leaves_the_users_files_in_place(home, name):
    root, table, done = home
    args, folder, written = table[name]
    r = done[name] if name in done else ros2_run(name, *args, cwd=root)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert (folder / written).is_file(), sorted(p.name for p in folder.iterdir())
    assert changed(root, USER_FILES) == [] and changed(folder, INSIDE_FILES) == []


def test_a_campaign_folder_that_exists_is_resumed_not_refused(home):
    """The output checks keep the campaigns' resume: the same command into its own folder
    finds its finished run, computes nothing and leaves the run's files as they were."""
    root, table, _ = home
    args, folder, _ = table["ch5_table55"]
    if not (folder / "esn-fd" / "runs" / "run_000.json").exists():
        assert ros2_run("ch5_table55", *args, cwd=root).returncode == 0
    runs = {p: p.read_bytes() for p in (folder / "esn-fd" / "runs").iterdir()}
    r = ros2_run("ch5_table55", *args, cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "runs 1/1" in r.stderr.splitlines()[0], r.stderr
    assert {p: p.read_bytes() for p in (folder / "esn-fd" / "runs").iterdir()} == runs
    assert changed(folder, INSIDE_FILES) == []


# --- where a command must not write: refused before computing, nothing created ----------------
def test_an_output_that_is_one_of_the_inputs_is_refused(home):
    """ch3_table32 / ch3_disturbed / ch3_sweep into the table 3.1 folder they read would
    overwrite its results.json; ch3_models into the folder of its --am would copy the model onto itself;
    ch5_eval's result.json onto a controller named so."""
    root, table, _ = home
    t31, amf = root / "ch3_table31", root / "ch3_anticipation" / "anticipation_h0.npz"
    before = {p: p.read_bytes() for p in (t31 / "results.json", t31 / "table.md", amf)}
    one_line_error(
        ros2_run("ch3_table32", "--from", t31, "--runs", 2, "--steps", 20, "--out", t31, cwd=root),
        "results.json",
        "--from",
    )
    one_line_error(
        ros2_run("ch3_disturbed", "--from", t31, "--am", amf, "--runs", 2, "--steps", 20, "--out", t31, cwd=root),
        "results.json",
        "--from",
    )
    one_line_error(
        ros2_run(
            "ch3_sweep",
            "--from",
            t31,
            "--am",
            amf,
            "--losses",
            -1,
            "--wear",
            "--modes",
            "none",
            "--runs",
            2,
            "--steps",
            20,
            "--out",
            t31,
            cwd=root,
        ),
        "results.json",
        "--from",
    )
    assert not (t31 / "cases").exists()
    one_line_error(
        ros2_run("ch3_models", "--from", t31, "--am", amf, "--hidden", 0, "--dest", amf.parent, cwd=root),
        "anticipation_h0.npz",
        "--am",
    )
    assert not (amf.parent / "controller_h0.npz").exists()
    assert {p: p.read_bytes() for p in before} == before
    ctrl = root / "ch5_evolve" / "c.npz"
    named = root / "evalin" / "result.json"
    named.parent.mkdir()
    named.write_bytes(ctrl.read_bytes())
    r = ros2_run("ch5_eval", "--controller", named, "--seeds", "0:2", "--out", named.parent, cwd=root)
    one_line_error(r, str(named), "--controller")
    assert named.read_bytes() == ctrl.read_bytes() and "success" not in r.stdout


def test_an_existing_controller_file_is_replaced_only_with_force(home):
    root, _, _ = home
    mine = root / "notes.txt"
    r = ros2_run("ch5_evolve", "--out", mine, "--k", 2, "--n", 10, "--budget", 12, "--popsize", 6, cwd=root)
    one_line_error(r, str(mine), "exists", "--force")
    summary = root / "project" / "thesis.json"  # the summary of --out thesis.tex
    summary.write_bytes(b"{}")
    r = ros2_run(
        "ch5_evolve",
        "--out",
        root / "project" / "thesis.npz",
        "--k",
        2,
        "--n",
        10,
        "--budget",
        12,
        "--popsize",
        6,
        cwd=root,
    )
    one_line_error(r, str(summary), "exists")
    assert summary.read_bytes() == b"{}" and not (root / "project" / "thesis.npz").exists()
    summary.unlink()
    assert changed(root, USER_FILES) == []
    r = ros2_run(
        "ch5_evolve",
        "--out",
        root / "ch5_evolve" / "c.npz",
        "--force",
        "--k",
        2,
        "--n",
        10,
        "--budget",
        12,
        "--popsize",
        6,
        cwd=root,
    )
    assert r.returncode == 0, r.stderr[-2000:]


def writers(root):
    """Every command that writes, with the smallest arguments it needs besides its output."""
    t31, amf = root / "ch3_table31", root / "ch3_anticipation" / "anticipation_h0.npz"
    ctrl = root / "ch5_evolve" / "c.npz"
    return {
        "ch3_table31": ["--runs", 1, "--evals", 20, "--out"],
        "ch3_table32": ["--from", t31, "--out"],
        "ch3_anticipation": ["--reps", 1, "--out"],
        "ch3_goforward": ["--am", amf, "--out"],
        "ch3_disturbed": ["--from", t31, "--am", amf, "--out"],
        "ch3_models": ["--from", t31, "--am", amf, "--hidden", 0, "--dest"],
        "ch3_sweep": ["--from", t31, "--am", amf, "--out"],
        "ch4_table43": ["--out"],
        "ch4_table44": ["--out"],
        "ch4_dagger": ["--out"],
        "ch4_mpl": ["--out"],
        "ch5_eval": ["--controller", ctrl, "--seeds", "0:2", "--out"],
        "ch5_table55": ["--runs", 1, "--out"],
        "ch5_kstudy": ["--runs", 1, "--out"],
        "ch5_nstudy": ["--runs", 1, "--out"],
        "ch5_counting": ["--out"],
    }


def test_an_output_folder_that_is_a_file_is_refused_before_computing(home):
    """--out naming a file (ch5_eval used to evaluate, print, then fail; the others to fail
    with a traceback) or a path under a file: one line naming it, exit 2, no result printed,
    the file untouched."""
    root, _, _ = home
    cases = [(name, args, root / "notes.txt", "is a file, not a folder") for name, args in writers(root).items()]
    cases += [
        (name, writers(root)[name], root / "notes.txt" / "results", f"{root / 'notes.txt'} is a file")
        for name in ("ch5_eval", "ch4_dagger", "ch5_table55")
    ]
    done = ros2_runs([(name, [*args, target]) for name, args, target, _ in cases], root)
    for (name, _, target, words), r in zip(cases, done):
        one_line_error(r, str(target), words)
        assert "success" not in r.stdout and "|" not in r.stdout, name
    assert changed(root, USER_FILES) == []


def test_bad_cells_and_report_only_on_nothing_are_refused_before_any_campaign(home):
    """--cells esn-xx used to run the cell and then fail on the table (the runs kept, the
    table lost); --report-only on a folder that is not there failed writing the table."""
    root, _, _ = home
    r = ros2_run(
        "ch5_table55",
        "--out",
        root / "cells",
        "--cells",
        "esn-fd,esn-xx",
        "--runs",
        1,
        "--budget",
        12,
        "--k",
        2,
        "--popsize",
        6,
        "--backend",
        "local:1",
        cwd=root,
    )
    one_line_error(r, "esn-xx", "--cells")
    assert not (root / "cells").exists()
    for name in ("ch5_table55", "ch5_kstudy"):
        one_line_error(
            ros2_run(name, "--out", root / "nothing", "--report-only", cwd=root),
            str(root / "nothing"),
            "no such folder",
        )
    assert not (root / "nothing").exists()


def free_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_backend_that_cannot_work_is_refused_before_anything_is_created(home):
    """An unreachable Ray head is reported as such (Ray itself talks of token authentication),
    an unresolvable host and an address that cannot be parsed name the address, local:0 is
    refused: one line, exit 2, no results folder."""
    root, _, _ = home
    port = free_port()
    cases = {
        f"ray:127.0.0.1:{port}": ("connection refused", f"127.0.0.1:{port}"),
        "ray:no.such.host.invalid:6379": ("cannot resolve host", "no.such.host.invalid"),
        "ray:garbage": ("cannot parse", "garbage"),
        "ray:no.such.host": ("cannot parse", "no.such.host"),
        "local:0": ("local:0",),
    }
    runs = [("ch5_table55", ["--runs", 1, "--budget", 12, "--cells", "esn-fd", "--k", 2], spec) for spec in cases]
    runs += [
        ("ch5_kstudy", ["--runs", 1, "--budget", 12, "--ks", 2], "local:0"),
        ("ch3_table31", ["--runs", 1, "--evals", 20, "--hidden", 0], f"ray:127.0.0.1:{port}"),
        ("ch3_anticipation", ["--reps", 1, "--hidden", 0], "local:0"),
    ]
    done = ros2_runs(
        [(name, [*extra, "--backend", spec, "--out", root / f"backend_{name}"]) for name, extra, spec in runs], root
    )
    for (name, _, spec), r in zip(runs, done):
        out = root / f"backend_{name}"
        one_line_error(r, *cases[spec])
        assert "token" not in r.stderr.lower()
        assert not out.exists(), (name, spec)


def test_comb_files_that_are_binary_or_not_utf8_are_one_line_naming_the_file(home):
    root, _, _ = home
    mazes = root / "mazes"
    mazes.mkdir()
    (mazes / "binary.yaml").write_bytes(bytes(range(256)))
    (mazes / "latin1.yaml").write_bytes("description: 'comb d=0.5 caf\u00e9'\n".encode("latin-1"))
    (mazes / "nul.yaml").write_bytes(b"boxes: []\x00\n")
    ctrl = root / "ch5_evolve" / "c.npz"
    for f, words in (
        (mazes / "binary.yaml", "not UTF-8"),
        (mazes / "latin1.yaml", "not UTF-8"),
        (mazes / "nul.yaml", "not valid YAML"),
    ):
        one_line_error(ros2_run("ch5_eval", "--controller", ctrl, "--mazes", f, cwd=root), str(f), words)
    only = root / "mazes_folder"  # a folder of comb files holding one that is binary
    only.mkdir()
    (only / "comb_0000.yaml").write_bytes(b"\xff\xfe\x00binary")
    one_line_error(
        ros2_run("ch5_eval", "--controller", ctrl, "--mazes", only, cwd=root), str(only / "comb_0000.yaml"), "not UTF-8"
    )
