"""Every package.xml declares what its package's code imports (scripts/check_imports.py walks
each .py file's imports, function-level ones included), and the checker itself catches an
undeclared workspace or third-party import with its file and line."""

import pathlib
import re

import pytest
import yaml

from ros_marking import check_imports  # scripts/check_imports.py, loaded once

ROOT = pathlib.Path(__file__).resolve().parents[1]

PACKAGES = check_imports.python_packages()
PENDING: dict = {}  # package name -> why its package.xml may lag (strict xfail); none now


def _params():
    return [
        pytest.param(
            p, id=p.name, marks=[pytest.mark.xfail(reason=PENDING[p.name], strict=True)] if p.name in PENDING else []
        )
        for p in PACKAGES
    ]


@pytest.mark.parametrize("package_dir", _params())
def test_package_declares_its_imports(package_dir):
    findings = check_imports.check_package(package_dir)
    assert not findings, "undeclared imports:\n" + "\n".join(str(f) for f in findings)


def test_every_python_package_is_checked():
    names = {p.name for p in PACKAGES}
    assert {
        "khepera_common",
        "khepera_protocol",
        "khepera_learning",
        "khepera_sim",
        "lbd_recorder",
        "lbd_training",
        "khepera_driver",
        "anticipation",
        "khepera_ros2cli",
        "khepera_viz",
    } <= names
    assert "khepera_msgs" not in names  # interfaces only, no Python


def _package(tmp_path, depends=()):
    pkg = tmp_path / "demo_pkg"
    (pkg / "demo_pkg").mkdir(parents=True)
    deps = "".join(f"  <exec_depend>{d}</exec_depend>\n" for d in depends)
    (pkg / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="3">\n  <name>demo_pkg</name>\n  <version>0.0.0</version>\n'
        f"{deps}  <export><build_type>ament_python</build_type></export>\n</package>\n"
    )
    (pkg / "setup.py").write_text("from setuptools import setup\n")
    (pkg / "demo_pkg" / "__init__.py").write_text("")
    (pkg / "demo_pkg" / "core.py").write_text(
        "import os\n"
        "from . import helper\n"
        "from demo_pkg import other\n"
        "\n"
        "\n"
        "def fast(x):\n"
        "    import numba\n"
        "    return numba.njit(x)\n"
        "\n"
        "\n"
        "def world():\n"
        "    if True:\n"
        "        from khepera_sim import x\n"
        "    return x\n"
    )
    return pkg


def test_checker_reports_undeclared_function_level_imports(tmp_path):
    pkg = _package(tmp_path)
    findings = check_imports.check_package(pkg)
    got = sorted((f.path.relative_to(pkg).as_posix(), f.line, f.module, f.key) for f in findings)
    assert got == [
        ("demo_pkg/core.py", 7, "numba", "python3-numba-pip"),
        ("demo_pkg/core.py", 13, "khepera_sim", "khepera_sim"),
    ]
    text = "\n".join(str(f) for f in findings)
    assert "core.py:7: import 'numba'" in text and "core.py:13: import 'khepera_sim'" in text
    # the command line says so too, and fails
    assert check_imports.main([str(pkg)]) == 1


def test_checker_accepts_declared_imports(tmp_path):
    pkg = _package(tmp_path, depends=("python3-numba-pip", "khepera_sim"))
    assert check_imports.check_package(pkg) == []
    assert check_imports.main([str(pkg)]) == 0


def test_checker_names_an_unknown_library(tmp_path):
    pkg = _package(tmp_path, depends=("python3-numba-pip", "khepera_sim"))
    (pkg / "demo_pkg" / "more.py").write_text("import somelib_nobody_maps\n")
    [f] = check_imports.check_package(pkg)
    assert (f.module, f.key, f.line) == ("somelib_nobody_maps", None, 1)
    assert "no rosdep key known" in str(f)


def _pinned():
    names = set()
    for req in ("requirements-robot.txt", "requirements.txt", "requirements-ray.txt", "requirements-test.txt"):
        for line in (ROOT / req).read_text().splitlines():
            m = re.match(r"([A-Za-z0-9_.\-]+)", line.strip())
            if m and not line.startswith(("#", "-")):
                names.add(m.group(1).lower())
    return names


def test_pip_keys_are_defined_in_the_project_rosdep_file():
    rules = yaml.safe_load((ROOT / "rosdep" / "python.yaml").read_text())
    pinned = _pinned()
    for key in sorted({k for k in check_imports.THIRD_PARTY.values() if k.endswith("-pip")}):
        assert key in rules, f"{key} is not defined in rosdep/python.yaml"
        for os_name, rule in rules[key].items():
            for pip_name in rule["pip"]["packages"]:
                assert (
                    pip_name.lower() in pinned
                ), f"{key} ({os_name}) installs {pip_name}, which no requirements file pins"
    assert set(rules) <= set(check_imports.THIRD_PARTY.values()), "rosdep/python.yaml defines keys nothing uses"


def test_allow_list_entries_are_live():
    """Each allowed import still exists where the entry says, so the list cannot go stale."""
    for (pkg, rel, module), reason in check_imports.ALLOWED.items():
        assert reason
        path = check_imports.SRC / pkg / rel
        assert path.exists(), f"allow-list entry for a missing file: {pkg}/{rel}"
        assert module in {m for _, m in check_imports.imports(path)}, f"{pkg}/{rel} no longer imports {module}"
