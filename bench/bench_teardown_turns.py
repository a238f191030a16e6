"""How often a node's DDS teardown stalls when several stop at once, with and without
taking turns (khepera_common.node_main.teardown_turn), and what the turns cost.

--workers processes (one ROS domain per mode) each build a node of a bring-up's shape
(6 publishers at 20 Hz, 6 subscriptions, a context of its own), spin it, and at a
wall-clock boundary shared by all of them destroy it (destroy_node, which deletes the
DDS participant, then the context's shutdown), as a bring-up's nodes do at a Ctrl-C. They
build the next one half a period later, once every teardown is over, as processes that
exit would not send discovery while the others stop. A teardown still running after
--stall-s is a stall: faulthandler ends that process (exit 1, stack on its stderr) and it
is started again. Both modes run at the same time, each in its own domain, so they share
the machine's load. Prints per mode the teardowns, the stalls, and the teardown's
median / p99 / max (in 'turns', the wait for the turn included). Nothing is asserted.
Usage: source activate.sh && python bench/bench_teardown_turns.py [--workers 8] [--seconds 420]
"""

import argparse
import faulthandler
import os
import re
import subprocess
import sys
import threading
import time

WORKER = "--worker"


def worker(wid: int, period: float, until: float, turns: bool, stall_s: float):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from khepera_common.node_main import teardown_turn

    k = 0
    while time.time() < until - 2 * period:
        ctx = Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node(f"w{wid}_{k}", context=ctx)
        pubs = [node.create_publisher(String, f"/turns/t{i}", 10) for i in range(6)]
        for i in range(6):
            node.create_subscription(String, f"/turns/t{(i + wid) % 6}", lambda m: None, 10)
        node.create_timer(0.05, lambda: [p.publish(String(data="x")) for p in pubs])
        spin = SingleThreadedExecutor(context=ctx)
        spin.add_node(node)
        t_stop = (int(time.time() / period) + 2) * period  # the same boundary for every worker
        while (left := t_stop - time.time()) > 0:
            spin.spin_once(timeout_sec=min(0.05, left))
        spin.shutdown()
        t0 = time.monotonic()
        faulthandler.dump_traceback_later(stall_s, exit=True)
        if turns:
            with teardown_turn():
                node.destroy_node()
                ctx.shutdown()
        else:
            node.destroy_node()
            ctx.shutdown()
        faulthandler.cancel_dump_traceback_later()
        print(f"T {time.monotonic() - t0:.5f}", flush=True)
        while time.time() < t_stop + period / 2:
            time.sleep(0.01)
        k += 1


def _innermost_frame(stderr: str) -> str:
    """faulthandler's innermost frame of a stalled worker, its path from site-packages on
    (the printouts are kept in results/, which holds no absolute path)."""
    line = next((ln.strip() for ln in stderr.splitlines() if ln.strip().startswith("File ")), stderr[-200:])
    return re.sub(r'"[^"]*/(site-packages|bench)/', '"', line)


def run_mode(mode, args, domain, results):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), RCUTILS_LOGGING_SEVERITY_THRESHOLD="FATAL")
    until = time.time() + args.seconds
    times, stalls, lock = [], [], threading.Lock()

    def one(w):
        while time.time() < until - 3 * args.period:
            argv = [sys.executable, __file__, WORKER, str(w), str(args.period), str(until), mode, str(args.stall_s)]
            p = subprocess.run(argv, capture_output=True, text=True, env=env)
            with lock:
                times.extend(float(line.split()[1]) for line in p.stdout.splitlines() if line.startswith("T "))
                if p.returncode != 0:
                    stalls.append(_innermost_frame(p.stderr))

    threads = [threading.Thread(target=one, args=(w,)) for w in range(args.workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    results[mode] = (sorted(times), stalls)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=420.0)
    ap.add_argument("--period", type=float, default=3.0, help="s between two teardowns of a worker")
    ap.add_argument("--stall-s", type=float, default=6.0, help="a teardown this long is a stall")
    args = ap.parse_args()
    base = 1 + os.getpid() % 90
    results = {}
    modes = [
        threading.Thread(target=run_mode, args=(m, args, base + i, results)) for i, m in enumerate(("plain", "turns"))
    ]
    print(
        f"# bench_teardown_turns  {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  "
        f"{args.workers} workers per mode, {args.seconds:g} s, a teardown every {args.period:g} s",
        flush=True,
    )
    for t in modes:
        t.start()
    for t in modes:
        t.join()
    for mode in ("plain", "turns"):
        times, stalls = results[mode]
        n = len(times)
        if not n:
            print(f"{mode}: no teardown finished")
            continue
        q = lambda f: times[min(n - 1, int(f * n))] * 1e3  # noqa: E731
        print(
            f"{mode}: {n + len(stalls)} teardowns, {len(stalls)} stalled ({100 * len(stalls) / (n + len(stalls)):.2f} %); "
            f"teardown median {q(0.5):.0f} ms, p99 {q(0.99):.0f} ms, max {times[-1] * 1e3:.0f} ms"
        )
        for s in stalls:
            print(f"  stalled at: {s.strip()}")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == WORKER:
        w, per, until, mode, stall = sys.argv[2:7]
        worker(int(w), float(per), float(until), mode == "turns", float(stall))
    else:
        main()
