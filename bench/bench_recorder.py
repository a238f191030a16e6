"""Sustained recording rate of `ros2 run lbd_recorder record`, and dropped messages.

A publisher in this process sends a 320x240 rgb8 camera image at 30 Hz and proximity at
100 Hz (sensor-data QoS, as the sim and the driver publish them: best effort), each
numbered in its header stamp; the recorder (a separate process, real DDS, the default
chunk_period_s 0.5 s and fsync) records them for --seconds. The bag is then read back and
every missing number counts as a drop. Prints per run: messages/s and MB/s written,
drops per topic; and the median over --runs.
Usage: source activate.sh && python bench/bench_recorder.py [--runs 3] [--seconds 60]
"""

import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from khepera_msgs.msg import Proximity  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from lbd_recorder.bag_reader import open_reader  # noqa: E402
from ros_harness import SENSOR_QOS, NodeProcess, Probe  # noqa: E402

CAM_HZ, PROX_HZ = 30.0, 100.0
TOPICS = {"/khepera/camera/image_raw": CAM_HZ, "/khepera/proximity": PROX_HZ}


def one_run(seconds: float, folder: pathlib.Path, k: int) -> dict:
    bag = folder / f"bench{k}"
    rec = NodeProcess("lbd_recorder", "record", params={"output": str(bag), "topics": list(TOPICS)}).start()
    probe = Probe("bench_recorder")
    try:
        cam = probe.publisher(Image, "/khepera/camera/image_raw", qos=SENSOR_QOS)
        prox = probe.publisher(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
        img = Image(height=240, width=320, encoding="rgb8", step=960, data=bytes(240 * 960))
        pmsg = Proximity()
        probe.wait_for_subscribers(cam)
        probe.wait_for_subscribers(prox)
        rec.wait_for_log("recording /khepera/camera/image_raw")
        rec.wait_for_log("recording /khepera/proximity")
        time.sleep(0.5)  # the subscriptions' QoS matched (graph scan)
        sent = {t: 0 for t in TOPICS}
        t0 = time.monotonic()
        next_cam, next_prox = t0, t0
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            if now >= next_cam:
                img.header.stamp.sec = sent["/khepera/camera/image_raw"]
                cam.publish(img)
                sent["/khepera/camera/image_raw"] += 1
                next_cam += 1.0 / CAM_HZ
            if now >= next_prox:
                pmsg.header.stamp.sec = sent["/khepera/proximity"]
                prox.publish(pmsg)
                sent["/khepera/proximity"] += 1
                next_prox += 1.0 / PROX_HZ
            time.sleep(max(0.0, min(next_cam, next_prox) - time.monotonic()))
        elapsed = time.monotonic() - t0
        time.sleep(1.0)  # deliveries in flight
    finally:
        probe.close()
        rc = rec.stop()
    reader = open_reader(bag)
    got = {t: set() for t in TOPICS}
    try:
        for c, _, raw in reader.messages():
            # header.stamp.sec is the first int32 after the 4-byte CDR encapsulation header
            got[c.topic].add(int.from_bytes(bytes(raw[4:8]), "little", signed=True))
    finally:
        reader.close()
    size = sum(f.stat().st_size for f in bag.iterdir())
    drops = {t: sent[t] - len(got[t] & set(range(sent[t]))) for t in TOPICS}
    n = sum(len(g) for g in got.values())
    return {
        "rc": rc,
        "seconds": elapsed,
        "sent": sent,
        "drops": drops,
        "msgs_per_s": n / elapsed,
        "mb_per_s": size / elapsed / 1e6,
        "publish_rate": {t: sent[t] / elapsed for t in TOPICS},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.runs):
            r = one_run(args.seconds, pathlib.Path(tmp), k)
            results.append(r)
            print(
                f"run {k}: {r['msgs_per_s']:.1f} msg/s, {r['mb_per_s']:.2f} MB/s over {r['seconds']:.1f} s; "
                f"published {r['publish_rate']['/khepera/camera/image_raw']:.1f} Hz camera, "
                f"{r['publish_rate']['/khepera/proximity']:.1f} Hz proximity; drops {r['drops']}; rc {r['rc']}",
                flush=True,
            )
    total_drops = [sum(r["drops"].values()) for r in results]
    print(
        f"median over {len(results)} runs of {args.seconds:g} s: "
        f"{statistics.median(r['msgs_per_s'] for r in results):.1f} msg/s, "
        f"{statistics.median(r['mb_per_s'] for r in results):.2f} MB/s, drops {statistics.median(total_drops):g} "
        f"(max {max(total_drops)})"
    )


if __name__ == "__main__":
    main()
