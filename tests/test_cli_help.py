"""Every node answers --help with its parameters (defaults, units) and exits without starting."""

import subprocess

NODES = [
    ("khepera_sim", "sim", ["speed_limit", "world", "global_cmd_vel"], "R/proximity"),
    ("khepera_sim", "serial_emulator", ["link_path", "baud"], None),
    ("khepera_driver", "driver", ["port", "speed_limit"], "/diagnostics"),
    ("khepera_driver", "camera", ["source"], None),
    ("anticipation", "controller", ["base_speed"], None),
    ("lbd_recorder", "record", ["output", "topics"], None),
    ("khepera_viz", "foxglove", ["port", "topics"], None),
]


def test_every_node_prints_its_parameters_and_does_not_start(tmp_path):
    procs = [
        (
            n,
            subprocess.Popen(
                ["ros2", "run", n[0], n[1], "--help"],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=tmp_path,
            ),
        )
        for n in NODES
    ]
    for (pkg, exe, params, topic), p in procs:
        out, err = p.communicate(timeout=90)
        assert p.returncode == 0, err
        lines = out.splitlines()
        assert lines[0].startswith(f"usage: ros2 run {pkg} {exe} [--help]")
        assert any(ln.startswith("Parameters of node") for ln in lines)
        for name in params:
            assert any(ln.split()[:1] == [name] and "default" in ln for ln in lines), (name, out)
        if topic:
            assert "Topics and services:" in out and topic in out
        assert "[INFO]" not in out + err  # nothing started, nothing logged
    assert not list(tmp_path.iterdir())  # the recorder made no bag
    sim_help = procs[0][1]
    # units are in the descriptions
    assert sim_help.returncode == 0
    r = subprocess.run(["ros2", "run", "khepera_sim", "sim", "-h"], capture_output=True, text=True, timeout=60)
    assert "speed units" in r.stdout and "default 20.0" in r.stdout
