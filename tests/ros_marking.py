"""Which test files need ROS: the `ros` marker's one definition (tests/conftest.py applies it).

A test file is `ros` when, judged from its source (ast, nothing imported):

- it imports, anywhere (function-level included: the tests run those), a ROS module
  (rclpy, launch, ament_index_python, the message packages: khepera_msgs, std_msgs, any
  `*_msgs` / `*_srvs` / `*_interfaces`), or a module that does so when it is imported: a
  test helper (ros_harness) or a workspace module (a node, khepera_common.ros_msgs, ...),
  followed through their own module-level imports;
- it runs the `ros2` command (a string "ros2" or "ros2 ..." in it: `ros2 run`, the
  verbs, which need the colcon install and DDS);
- or it is listed in ROS_FILES below (what the source does not show, with the reason;
  there a single test can be named too).

Everything else tests the pure cores: `pytest -m "not ros"` runs it with only the Python
sources on the path (no colcon build, no message packages), and conftest.py does not even
import the `ros` files then, since their imports would fail on such a machine.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import pathlib
import sys

TESTS = pathlib.Path(__file__).resolve().parent
SRC = TESTS.parent / "ros2_ws" / "src"


def _load_check_imports():
    """scripts/check_imports.py (stdlib only), the repository's one import walker."""
    if "check_imports" not in sys.modules:
        spec = importlib.util.spec_from_file_location("check_imports", TESTS.parent / "scripts" / "check_imports.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["check_imports"] = module
        spec.loader.exec_module(module)
    return sys.modules["check_imports"]


check_imports = _load_check_imports()

ROS_MODULES = {
    "rclpy",
    "launch",
    "launch_ros",
    "launch_testing",
    "ament_index_python",
    "rosidl_runtime_py",
    "rosidl_parser",
    "rosbag2_py",
    "ros2cli",
    "rcl_interfaces",
    "builtin_interfaces",
    "rosgraph_msgs",
    "std_srvs",
}
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")

# What needs ROS although the source does not show it (an interpreter or a script the test
# starts, a function-level import in the code it calls): "file.py" (the whole file) or
# "file.py::test_name" (that test alone) -> why.
ROS_FILES: dict[str, str] = {
    "test_cli_node.py": "its interpreters import khepera_ros2cli.graph, which imports rclpy",
    "test_nodes_import_no_simulator.py": "its interpreters import the nodes (rclpy, khepera_msgs)",
    "test_main_job.py": "scripts/main_job.py starts the nodes with `ros2 run`",
    "test_tf_bag.py": "its bag is recorded by scripts/main_job.py, which starts the nodes with `ros2 run`",
    "test_ch4_image_esn.py": "scripted_teacher.ball_demonstration_bag writes its bags with khepera_msgs",
    "test_key_readout.py": "scripted_teacher.ball_demonstration_bag writes its bags with khepera_msgs",
    "test_ray_backend.py::test_main_job_and_local_campaigns_do_not_need_ray": "it imports scripts/main_job.py, which imports khepera_common.ros_msgs (khepera_msgs)",
}


def is_ros_module(name: str) -> bool:
    top = name.split(".")[0]
    return top in ROS_MODULES or top.endswith(ROS_SUFFIXES)


def _imports(tree: ast.AST, module_level_only: bool) -> list[tuple[str, list[str]]]:
    """(module, names imported from it) for each import; module_level_only skips function bodies
    (what runs when the module is imported). The walk is scripts/check_imports.py's."""
    return [(module, names) for _, module, names in check_imports.import_statements(tree, module_level_only)]


@functools.lru_cache(maxsize=None)
def _workspace_packages() -> dict[str, pathlib.Path]:
    """Importable package name -> its source folder, for every Python package of the workspace."""
    out = {}
    if SRC.is_dir():
        for pkg in SRC.iterdir():
            for inner in pkg.glob("*/__init__.py"):
                out[inner.parent.name] = inner.parent
    return out


def _module_file(name: str) -> pathlib.Path | None:
    """The source file of a workspace module or a test helper, else None (a library)."""
    parts = name.split(".")
    helper = TESTS / f"{parts[0]}.py"
    if len(parts) == 1 and helper.is_file():
        return helper
    root = _workspace_packages().get(parts[0])
    if root is None:
        return None
    path = root.joinpath(*parts[1:])
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _modules_loaded(module: str, names: list[str]) -> list[str]:
    """What `from module import names` (or `import module`) loads: the module and its parent
    packages, and each name that is itself a submodule."""
    parts = module.split(".")
    loaded = [".".join(parts[:i]) for i in range(1, len(parts) + 1)]
    loaded += [f"{module}.{n}" for n in names if _module_file(f"{module}.{n}") is not None]
    return loaded


@functools.lru_cache(maxsize=None)
def _edges(module: str) -> tuple[str, ...]:
    """The modules that importing this workspace module or test helper imports in turn
    (module-level imports; relative ones resolved); () for a library."""
    path = _module_file(module)
    if path is None:
        return ()
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):  # relative imports, resolved against the package
        if isinstance(node, ast.ImportFrom) and node.level:
            parts = package.split(".") if package else []
            base = parts[: len(parts) - (node.level - 1)]
            node.module, node.level = ".".join(base + ([node.module] if node.module else [])), 0
    return tuple(m for mod, names in _imports(tree, module_level_only=True) for m in _modules_loaded(mod, names))


def _loads_ros(modules) -> bool:
    """True when importing any of these modules imports a ROS module, directly or through
    workspace modules and test helpers."""
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        if is_ros_module(m):
            return True
        todo.extend(_edges(m))
    return False


def _runs_ros2(tree: ast.AST) -> bool:
    return any(
        isinstance(n, ast.Constant) and isinstance(n.value, str) and (n.value == "ros2" or n.value.startswith("ros2 "))
        for n in ast.walk(tree)
    )


def ros_tests(path: pathlib.Path) -> set[str]:
    """The tests of a file that ROS_FILES names one by one."""
    return {key.partition("::")[2] for key in ROS_FILES if key.startswith(f"{path.name}::")}


@functools.lru_cache(maxsize=None)
def needs_ros(path: pathlib.Path) -> bool:
    """Whether the test file at `path` needs ROS (see the module docstring)."""
    if path.name in ROS_FILES:
        return True
    tree = ast.parse(path.read_text(), str(path))
    if _runs_ros2(tree):
        return True
    return _loads_ros(m for mod, names in _imports(tree, module_level_only=False) for m in _modules_loaded(mod, names))
