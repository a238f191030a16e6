"""A campaign command killed outright (SIGKILL: no chance to shut its pool down) must not
leave its local workers computing for nobody: each worker asks the kernel to be killed with
its parent (backends.die_with_parent)."""

import os
import signal
import subprocess
import sys
import time

import pytest

from test_bringup_lifecycle import alive  # running, a zombie counting as gone

CHILD = """
import threading, time
from khepera_learning.backends import LocalBackend

if __name__ == "__main__":                               # spawned workers import this file
    b = LocalBackend(2)
    pool = b._get_pool()
    it = b.map_unordered(time.sleep, [(300,), (300,)])   # two runs that would take 5 minutes
    threading.Thread(target=next, args=(it,), daemon=True).start()    # the generator submits them
    while len(pool._processes or ()) < 2:
        time.sleep(0.05)
    print(*pool._processes, flush=True)
    time.sleep(600)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_the_workers_of_a_killed_parent_die_with_it(tmp_path):
    (tmp_path / "campaign_parent.py").write_text(CHILD)
    parent = subprocess.Popen([sys.executable, str(tmp_path / "campaign_parent.py")], stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in parent.stdout.readline().split()]
    assert len(workers) == 2 and all(alive(p) for p in workers)
    time.sleep(1.0)  # both are inside their 300 s sleep
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=30)
    deadline = time.monotonic() + 60  # generous: the kernel acts at once
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in workers if alive(p)]
    for p in left:  # do not leave them behind either way
        os.kill(p, signal.SIGKILL)
    assert left == [], f"workers {left} outlived their killed parent"
