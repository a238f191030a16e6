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

# One DDS domain per test session (pytest-xdist workers would each need their own):
# derived from the pid so that concurrent runs on one machine don't hear each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
