"""Shared test set-up: pure-core tests import the packages from the source tree; ROS tests
(marked `ros`, below) need the activated environment (test.sh does it) and get their own
ROS_DOMAIN_ID. `pytest -m "not ros"` runs the cores alone, without a colcon build."""

import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
_PACKAGE_DIRS = [str(pkg) for pkg in sorted(SRC.iterdir()) if (pkg / "setup.py").exists()]
for pkg in _PACKAGE_DIRS:
    if pkg not in sys.path:
        sys.path.insert(0, pkg)
sys.path.insert(0, str(ROOT / "tests"))
# Without the colcon install on PYTHONPATH (activate.sh not sourced: a venv of the pip
# requirements and no build, where `pytest -m "not ros"` runs the cores), the Python
# interpreters the tests start import the packages from their sources too.
_PYTHONPATH = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
if not any(str(ROOT / "ros2_ws" / "install") in p for p in _PYTHONPATH):
    os.environ["PYTHONPATH"] = os.pathsep.join(_PACKAGE_DIRS + [p for p in _PYTHONPATH if p not in _PACKAGE_DIRS])


def _claim_domain() -> str:
    """A DDS domain no other test session on this machine holds: the first of 1..100 (from
    the pid on) whose lock file this process can lock; kept for the session's lifetime
    (the OS drops the lock when the process ends, even on SIGKILL)."""
    import fcntl
    import tempfile

    start = os.getpid() % 100
    for k in range(100):
        domain = 1 + (start + k) % 100
        f = open(pathlib.Path(tempfile.gettempdir()) / f"khepera_tests_domain_{domain}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _DOMAIN_LOCK.append(f)
        return str(domain)
    return str(1 + start)  # all taken: share one, as before


_DOMAIN_LOCK = []
# One DDS domain per test process, locked so that two suites running at once on one machine,
# or two pytest-xdist workers of one suite, never share one. A worker inherits the domain
# its controller claimed (KHEPERA_TESTS_DOMAIN_OWNER names the claiming process) and claims
# its own; a ROS_DOMAIN_ID the user set is kept.
_CLAIMED_BY = os.environ.get("KHEPERA_TESTS_DOMAIN_OWNER")
if "ROS_DOMAIN_ID" not in os.environ or (_CLAIMED_BY and _CLAIMED_BY != str(os.getpid())):
    os.environ["ROS_DOMAIN_ID"] = _claim_domain()
    os.environ["KHEPERA_TESTS_DOMAIN_OWNER"] = str(os.getpid())
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


import pytest  # noqa: E402  (after the path set-up above)
from ros_marking import needs_ros, ros_tests  # noqa: E402


# --- the `ros` marker (pytest.ini registers it; ros_marking.py says which files get it) ---
def _selects_no_ros_test(config) -> bool:
    """True when the -m expression deselects every test marked `ros`, whatever its other marks
    (e.g. `-m "not ros"`)."""
    expr = (config.getoption("markexpr", "") or "").strip()
    if not expr:
        return False
    try:
        from _pytest.mark.expression import Expression

        compiled = Expression.compile(expr)
        return not any(
            compiled.evaluate(lambda name, **kw: name == "ros" or (others and not kw)) for others in (False, True)
        )
    except Exception:  # an expression or a pytest this does not understand: collect as usual
        return False


def pytest_ignore_collect(collection_path, config):
    """With `ros` tests deselected, their files are not even imported: on a machine without
    the colcon build their imports (khepera_msgs, ros_harness, ...) would fail."""
    if (
        collection_path.suffix == ".py"
        and collection_path.name.startswith("test_")
        and collection_path.resolve().parent == ROOT / "tests"
        and _selects_no_ros_test(config)
        and needs_ros(collection_path)
    ):
        return True
    return None


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.resolve().parent == ROOT / "tests" and (
            needs_ros(item.path) or getattr(item, "originalname", None) in ros_tests(item.path)
        ):
            item.add_marker(pytest.mark.ros)


@pytest.fixture(scope="session")
def ray_here():
    """A RayBackend that starts Ray on this machine (2 CPUs, own temp dir and token), one per
    test session: Ray caches the token of the first Ray a process starts, so a second one
    started in the same process with another token is refused ("InvalidAuthToken")."""
    import secrets
    import shutil
    import tempfile
    from khepera_learning.ray_backend import RayBackend
    from ray_rig import node_pids

    base = tempfile.mkdtemp(prefix="kray")  # short: Ray's unix socket paths are long
    token = os.path.join(base, "token")
    pathlib.Path(token).write_text(secrets.token_hex(32))
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN_PATH", "RAY_USAGE_STATS_ENABLED")}
    os.environ.update(RAY_AUTH_TOKEN_PATH=token, RAY_USAGE_STATS_ENABLED="0")
    backend = RayBackend(num_cpus=2, temp_dir=os.path.join(base, "ray"), object_store_memory=100_000_000)
    try:
        yield backend.start()
    finally:
        backend.close()
        left = node_pids(os.path.join(base, "ray"))
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(base, ignore_errors=True)
        assert not left, f"Ray processes left after close(): {left}"
