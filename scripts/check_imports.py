#!/usr/bin/env python3
"""Every import a package's code makes must be declared in its package.xml.

Walks each .py file of a package with `ast` (module-level and function-level imports,
`import x` and `from x import y`; relative imports are the package itself), maps each
top-level import name to the package that provides it (the standard library needs nothing;
workspace and ROS packages are their own rosdep keys; third-party libraries go through
THIRD_PARTY below) and reports every one the package.xml does not declare, with its file
and line. Pure Python (stdlib only): it needs neither ROS nor the libraries it checks.

    python scripts/check_imports.py                      # every package in ros2_ws/src
    python scripts/check_imports.py ros2_ws/src/lbd_recorder

Exit code 1 when something is undeclared. The pip-only keys (`*-pip`) are defined in
rosdep/python.yaml at the repository root (see the README, "Dependencies").
"""

import ast
import pathlib
import re
import sys
import xml.etree.ElementTree as ET
from typing import Dict, Iterable, List, NamedTuple, Optional, Set, Tuple

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"

# Third-party import name -> the rosdep key a package.xml declares for it. The ROS keys
# where rosdistro has one; else a pip key of rosdep/python.yaml (same spelling: python3-<pip name>-pip).
THIRD_PARTY: Dict[str, str] = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",  # PyYAML
    "cv2": "python3-opencv",  # opencv-python(-headless) on pip
    "matplotlib": "python3-matplotlib",
    "scipy": "python3-scipy",
    "serial": "python3-serial",  # pyserial
    "mcap": "python3-mcap-pip",
    "rosbags": "python3-rosbags-pip",
    "cma": "python3-cma-pip",  # pycma
    "numba": "python3-numba-pip",
    # llvmlite is numba's compiler back end: numba installs it at the version it pins, and a
    # second, independent install could break that pin.
    "llvmlite": "python3-numba-pip",
    "threadpoolctl": "python3-threadpoolctl-pip",
    "ray": "python3-ray-pip",
    "pymunk": "python3-pymunk-pip",
    "neat": "python3-neat-python-pip",  # neat-python
    "foxglove": "python3-foxglove-sdk-pip",  # foxglove-sdk
    "websockets": "python3-websockets-pip",
}

# ROS packages that are not in this workspace and whose name does not say so (a name
# ending in _msgs, _srvs or _interfaces is taken as a ROS interface package).
ROS_PACKAGES: Set[str] = {
    "rclpy",
    "ament_index_python",
    "rosidl_runtime_py",
    "rosbag2_py",
    "launch",
    "launch_ros",
    "ros2cli",
    "tf2_ros",
}
ROS_INTERFACE = re.compile(r".+_(msgs|srvs|interfaces)$")

# Imports that need not be declared, each for a reason; keyed by (package, file relative to
# the package directory, top-level import name). Only imports guarded for an optional feature
# (or the build tool) belong here: everything else is declared in package.xml.
ALLOWED: Dict[Tuple[str, str, str], str] = {
    # The Ray backend is the optional cluster extra (requirements-ray.txt): imported only when
    # a campaign asks for it, and a missing Ray is a RayBackendError naming the install line.
    (
        "khepera_learning",
        "khepera_learning/ray_backend.py",
        "ray",
    ): "optional cluster backend; ImportError -> RayBackendError with the install hint",
    # scipy is one of the ESN's optional state-update engines, chosen only when importable
    # (esn._importable) or asked for by name; numpy and numba cover every default.
    ("khepera_learning", "khepera_learning/esn.py", "scipy"): "optional ESN engine, used only when importable",
    # numba is khepera_learning's optional accelerator (its README: pure numpy models): the
    # ESN's engine "auto" takes it only when importable, ffnn falls back to numpy on an
    # ImportError of _backprop_numba, and backends touches numba only once it is loaded.
    # (khepera_batch, the batch engine, needs numba and declares it.)
    (
        "khepera_learning",
        "khepera_learning/_esn_numba.py",
        "numba",
    ): "optional ESN engine, loaded only when numba is importable or asked for",
    (
        "khepera_learning",
        "khepera_learning/_backprop_numba.py",
        "numba",
    ): "optional back-propagation engine, ffnn falls back to numpy without it",
    (
        "khepera_learning",
        "khepera_learning/backends.py",
        "numba",
    ): "sets numba's thread count only when numba is already in sys.modules",
}

# setup.py runs at build time under the ament_python build type, which is setuptools itself:
# any package's setup.py may import it without declaring it.
BUILD_TOOLS: Set[str] = {"setuptools"}

RUNTIME_TAGS = ("depend", "exec_depend")
BUILD_TAGS = ("depend", "build_depend", "buildtool_depend")


class Finding(NamedTuple):
    package: str
    path: pathlib.Path  # the file, as given (absolute when the package dir is)
    line: int
    module: str  # top-level import name
    key: Optional[str]  # the rosdep key to declare; None when the checker knows none

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}"
        if self.key is None:
            return (
                f"{where}: import {self.module!r}: no rosdep key known for it "
                f"(add it to THIRD_PARTY in scripts/check_imports.py)"
            )
        return f"{where}: import {self.module!r} needs <exec_depend>{self.key}</exec_depend> in package.xml"


def workspace_packages(src: pathlib.Path = SRC) -> Set[str]:
    """The names of the packages in a colcon source folder (from their package.xml)."""
    names = set()
    for xml in src.glob("*/package.xml"):
        names.add(ET.parse(xml).getroot().findtext("name", "").strip())
    return names


def declared(package_dir: pathlib.Path, tags: Iterable[str]) -> Set[str]:
    root = ET.parse(package_dir / "package.xml").getroot()
    return {(el.text or "").strip() for tag in tags for el in root.findall(tag)}


def own_names(package_dir: pathlib.Path) -> Set[str]:
    """Top-level import names the package itself provides (its python packages and modules)."""
    names = {p.parent.name for p in package_dir.glob("*/__init__.py")}
    names |= {p.stem for p in package_dir.glob("*.py") if p.name != "setup.py"}
    return names


def import_statements(tree: ast.AST, module_level_only: bool = False) -> List[Tuple[int, str, List[str]]]:
    """(line, module, names imported from it) for every absolute import in a tree: `import a.b`
    gives ("a.b", []), `from a import b, c` ("a", ["b", "c"]). module_level_only skips
    function bodies (what runs when the module is imported). The one import walker of the
    repository: tests/ros_marking.py uses it too."""
    found: List[Tuple[int, str, List[str]]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if module_level_only and isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(child, ast.Import):
                found.extend((child.lineno, a.name, []) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.append((child.lineno, child.module, [a.name for a in child.names]))
            visit(child)

    visit(tree)
    return found


def imports(path: pathlib.Path) -> List[Tuple[int, str]]:
    """(line, top-level name) of every absolute import in a file, at any depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return sorted((line, module.split(".")[0]) for line, module, _ in import_statements(tree))


def key_for(name: str, workspace: Set[str]) -> Optional[str]:
    """The rosdep key that provides import `name`, "" for the standard library, None if unknown."""
    if name in sys.stdlib_module_names:
        return ""
    if name in workspace or name in ROS_PACKAGES or ROS_INTERFACE.match(name):
        return name
    return THIRD_PARTY.get(name)


def check_package(package_dir: pathlib.Path, workspace: Optional[Set[str]] = None) -> List[Finding]:
    """Every import of the package's .py files that its package.xml does not declare."""
    package_dir = pathlib.Path(package_dir)
    workspace = workspace_packages() if workspace is None else workspace
    name = ET.parse(package_dir / "package.xml").getroot().findtext("name", "").strip()
    runtime, build = declared(package_dir, RUNTIME_TAGS), declared(package_dir, BUILD_TAGS)
    own = own_names(package_dir) | {name}
    findings = []
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir).as_posix()
        setup = rel == "setup.py"
        have = build if setup else runtime
        for line, module in imports(path):
            if module in own or (name, rel, module) in ALLOWED or (setup and module in BUILD_TOOLS):
                continue
            key = key_for(module, workspace)
            if key == "" or (key is not None and key in have):
                continue
            findings.append(Finding(name, path, line, module, key))
    return findings


def python_packages(src: pathlib.Path = SRC) -> List[pathlib.Path]:
    """The packages of a source folder that hold Python code (ament_python ones)."""
    return sorted(p for p in src.iterdir() if (p / "package.xml").exists() and any(p.rglob("*.py")))


def main(argv: List[str]) -> int:
    dirs = [pathlib.Path(a) for a in argv] or python_packages()
    workspace = workspace_packages()
    findings = [f for d in dirs for f in check_package(d, workspace)]
    for f in findings:
        print(f)
    if findings:
        print(f"{len(findings)} undeclared import(s)", file=sys.stderr)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
