"""Shared test set-up: pure-core tests import the packages from the source tree; ROS tests
need the activated environment (test.sh does it) and get their own ROS_DOMAIN_ID."""
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
for pkg in sorted(SRC.iterdir()):
    if (pkg / "setup.py").exists() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))
sys.path.insert(0, str(ROOT / "tests"))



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
    return str(1 + start)            # all taken: share one, as before


_DOMAIN_LOCK = []
# One DDS domain per test session (pytest-xdist workers would each need their own), locked
# so that two suites running at once on one machine never share one.
if "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = _claim_domain()
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
