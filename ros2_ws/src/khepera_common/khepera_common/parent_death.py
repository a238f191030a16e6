"""Processes that die with the launcher that started them (Linux's parent-death signal).

A launcher killed with SIGKILL (or whose terminal and session vanish) can't stop its nodes,
and a driver left running keeps a real robot driving. So the bring-up starts each node
through this file, run as a script by path (stdlib only, so it starts in milliseconds):

    python parent_death.py EXE [ARGS ...]     # with $KHEPERA_LAUNCHER_PID in the environment

It arms prctl(PR_SET_PDEATHSIG, SIGTERM) and then becomes EXE (exec, same pid). The armed
signal survives exec (the kernel clears it only for set-user-ID and similar programs), so
it reaches the node process itself, whatever interpreter its script names. Nodes started
through something that forks instead of exec'ing (a shell wrapper) arm themselves too:
node_main.run_node calls arm_from_environment() at start-up.

Choices:
- SIGTERM, not SIGKILL: the node shuts down as on `kill PID` (rclpy turns it into an
  external shutdown), so a driver still stops the wheels and a recorder closes its bag.
- The signal fires when the parent *thread* that forked the child ends, not the parent
  process: the launcher must start its children from its main thread (Bringup.start
  checks that), or they would be stopped when a helper thread finishes.
- Arming happens after the fork, so a launcher that died in between is missed by the
  kernel; hence the check, once armed, that the launcher is still the parent (or alive).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

LAUNCHER_ENV = "KHEPERA_LAUNCHER_PID"
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
DEATH_SIGNAL = signal.SIGTERM
EXIT_LAUNCHER_GONE = 143  # as if the signal had come (128 + SIGTERM)


def arm(sig: int = DEATH_SIGNAL) -> bool:
    """Ask the kernel to send `sig` to this process when its parent thread ends; False where
    there is no prctl (not Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no libc prctl to call
        return False


def launcher_pid(environ=os.environ) -> int | None:
    text = environ.get(LAUNCHER_ENV, "")
    return int(text) if text.isdigit() and int(text) > 1 else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def arm_from_environment() -> bool:
    """In a process a launcher started ($KHEPERA_LAUNCHER_PID set): arm the parent-death
    signal; False if the launcher is gone already (the caller should end at once). Without
    the variable: nothing to do, True."""
    pid = launcher_pid()
    if pid is None:
        return True
    arm()
    # Armed relative to our parent: the launcher itself, or something it started (which dies
    # with it in turn). If neither is left, nobody will send the signal any more.
    return os.getppid() == pid or (os.getppid() != 1 and _alive(pid))


def main(argv) -> int:
    """The launcher's stand-in: arm, check that the launcher is still our parent, become EXE."""
    if len(argv) < 2:
        print(f"usage: {LAUNCHER_ENV}=PID python parent_death.py EXE [ARGS ...]", file=sys.stderr)
        return 2
    pid = launcher_pid()
    if pid is not None:
        arm()
        if os.getppid() != pid:  # the launcher died before we were armed
            return EXIT_LAUNCHER_GONE
    try:
        os.execv(argv[1], argv[1:])
    except OSError as exc:
        print(f"parent_death: can't run {argv[1]}: {exc.strerror}", file=sys.stderr)
        return 127


if __name__ == "__main__":
    sys.exit(main(sys.argv))
