"""A chapter-3 evolution campaign gives the same run files, byte for byte, whatever
computes it: in-process (local:1), in two worker processes (local:2) or on Ray, with one or two
numba and BLAS threads, and with numpy's CPU-specific code paths (its AVX2 sort among them)
turned off as on a machine that lacks them. Each variant is the real command in its own
process (thread counts and numpy's dispatch are fixed when a process starts). h0's fitness
values repeat (numpy's sort orders ties by CPU); h8's 90 weights with lambda 40 make
OpenBLAS's result depend on its thread count."""

import json
import os
import subprocess

from khepera_common.profiles import get_profile
from khepera_experiments.ch3_evolution import evolution_setting, evolve_run
from khepera_learning.campaign import Campaign
from khepera_learning.model_io import read_npz
import pytest

# One Ray at a time: under pytest-xdist every test of a Ray-starting file runs in one worker
# (two Rays starting at once on two cores time out in their start-up).
pytestmark = pytest.mark.xdist_group("ray")

# Small enough for CI (equal fitness values are common at this size: the fitness is a
# count of grid cells), long enough for CMA-ES's state to carry a difference forward.
COMMAND = [
    "ros2",
    "run",
    "khepera_experiments",
    "ch3_table31",
    "--hidden",
    "0",
    "8",
    "--runs",
    "3",
    "--evals",
    "160",
    "--popsize",
    "40",
    "--steps",
    "60",
]
VARIANTS = {  # two backends, numba and BLAS threads 2 / 1 per worker / 1, numpy with and without AVX2
    "local:1, 2 numba threads, 2 BLAS threads": (
        ["--backend", "local:1"],
        {"NUMBA_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2"},
    ),
    "local:2, a worker each with 1 numba thread": (["--backend", "local:2"], {}),
    "local:1, 1 numba thread, 1 BLAS thread, no AVX2 in numpy": (
        ["--backend", "local:1"],
        {"NUMBA_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NPY_DISABLE_CPU_FEATURES": "X86_V3"},
    ),
}


def run_files(folder):
    """Every run file's content that does not depend on when it ran (elapsed_s out)."""
    out = {}
    for path in sorted(folder.glob("h*/runs/run_*")):
        if path.suffix == ".json":
            doc = json.loads(path.read_text())
            doc.pop("elapsed_s")
            out[f"{path.parts[-3]}/{path.name}"] = json.dumps(doc, sort_keys=True)
        elif path.suffix == ".npz":
            arrays = read_npz(path)
            out[f"{path.parts[-3]}/{path.name}"] = {k: (v.dtype.str, v.shape, v.tobytes()) for k, v in arrays.items()}
    return out


def test_a_campaign_is_the_same_byte_for_byte_whatever_computes_it(tmp_path, ray_here):
    files = {}
    for name, (args, env) in VARIANTS.items():
        folder = tmp_path / f"variant{len(files)}"
        clean = {
            k: v
            for k, v in os.environ.items()
            if k not in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES")
        }
        r = subprocess.run(
            COMMAND + args + ["--out", str(folder)], env=dict(clean, **env), capture_output=True, text=True, timeout=600
        )
        assert r.returncode == 0, r.stdout + r.stderr
        files[name] = run_files(folder)
    reference_name, reference = next(iter(files.items()))
    assert len(reference) == 12  # 2 topologies x 3 runs, .json and .npz each
    for h in ("h0", "h8"):
        best = [json.loads(reference[f"{h}/run_00{i}.json"])["result"]["best_fitness"] for i in range(3)]
        assert all(0 < b < 1 for b in best)  # real runs
    genomes = [reference[f"h8/run_00{i}.npz"]["best_genome"] for i in range(3)]
    assert len(set(g[2] for g in genomes)) == 3  # different runs
    files["ray (started here, 2 CPUs)"] = on_ray(tmp_path / "ray", ray_here)
    for name, got in files.items():
        assert got.keys() == reference.keys(), name
        for file in reference:
            assert got[file] == reference[file], f"{file} differs between '{reference_name}' and '{name}'"


def on_ray(folder, backend):
    """The same campaigns as COMMAND on a Ray started here (conftest's `ray_here`: own temp dir
    and token, 2 CPUs), as ch3_table31 builds them (setting, name, seed 31 + h)."""
    for h in (0, 8):
        setting = evolution_setting(h, get_profile("thesis"), evals=160, popsize=40, steps=60)
        Campaign(
            folder / f"h{h}", f"table31_h{h}", setting, 3, evolve_run, 31 + h, backend=backend, progress=False
        ).run()
    return run_files(folder)


def test_the_activated_shell_pins_the_cpu_specific_kernels():
    """activate.sh pins OpenBLAS's kernels and numpy's code paths to an AVX2 machine's (what
    this one runs), so that an AVX-512 machine computes the same numbers."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    r = subprocess.run(
        [
            "bash",
            "-c",
            'source activate.sh && echo "$OPENBLAS_CORETYPE|$NPY_DISABLE_CPU_FEATURES" && '
            "python -c 'import numpy, threadpoolctl; print(threadpoolctl.threadpool_info()[0][\"architecture\"])'",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    pinned, arch = r.stdout.split()[0], r.stdout.split()[-1]
    with open("/proc/cpuinfo") as f:
        flags = set(f.read().split())
    if {"avx2", "fma"} <= flags:
        assert pinned.split("|")[0] == "Haswell" and "X86_V4" in pinned and arch == "Haswell", r.stdout
    else:
        assert pinned == "|", r.stdout
