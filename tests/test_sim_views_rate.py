"""The views (/tf, IR markers) are thinned by wall clock only when the sim runs faster than
`views_max_rate_hz`: as fast as possible they come at most at the cap, while at real time
every step carries its transform (separate sim process, real DDS)."""

import time

from rosgraph_msgs.msg import Clock
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker

from ros_harness import NodeProcess, Probe


def stamp(msg_stamp) -> float:
    return msg_stamp.sec + 1e-9 * msg_stamp.nanosec


def test_as_fast_as_possible_the_views_come_at_most_at_the_cap():
    cap = 5.0
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={"real_time_factor": 0.0, "camera_enabled": False, "top_view_rate_hz": 0.0, "views_max_rate_hz": cap},
    ).start()
    try:
        with Probe("views_cap") as probe:
            tf = probe.subscribe(TFMessage, "/tf", 100)
            ir = probe.subscribe(Marker, "/khepera/ir_markers", 10)
            clock = probe.subscribe(Clock, "/clock", 10)
            for sub in (tf, ir, clock):
                probe.wait_for_publishers(sub)
            probe.wait_for(tf)
            for sub in (tf, ir, clock):
                probe.clear(sub)
            start = time.monotonic()
            probe.wait_until(lambda: len(probe.messages(tf)) >= 6, what="6 transforms")
            elapsed = time.monotonic() - start
            n_tf, n_ir, n_clock = (len(probe.messages(s)) for s in (tf, ir, clock))
            # The bucket holds one second's worth (cap messages) on top of the rate.
            assert n_tf <= cap * elapsed + cap + 1 and n_ir <= cap * elapsed + cap + 1, (n_tf, n_ir, elapsed)
            assert n_clock > 2 * n_tf, (n_clock, n_tf)  # steps in between carried no view
            stamps = [stamp(m.transforms[0].header.stamp) for m in probe.messages(tf)]
            assert stamps == sorted(stamps)
    finally:
        sim.stop()


def test_at_real_time_every_step_carries_its_transform():
    sim = NodeProcess(
        "khepera_sim", "sim", params={"real_time_factor": 1.0, "camera_enabled": False, "top_view_rate_hz": 0.0}
    ).start()
    try:
        with Probe("views_every_step") as probe:
            tf = probe.subscribe(TFMessage, "/tf", 100)
            clock = probe.subscribe(Clock, "/clock", 100)
            probe.wait_for_publishers(tf)
            probe.wait_for_publishers(clock)
            probe.wait_for(tf)
            probe.wait_until(lambda: len(probe.messages(clock)) >= 25, what="25 steps")
            clocks = [stamp(m.clock) for m in probe.messages(clock)][1:-1]  # both ends may be cut
            probe.wait_until(
                lambda: stamp(probe.messages(tf)[-1].transforms[0].header.stamp) >= clocks[-1],
                what="the transforms to catch up",
            )
            tf_stamps = {round(stamp(m.transforms[0].header.stamp), 6) for m in probe.messages(tf)}
            missing = [t for t in clocks if round(t, 6) not in tf_stamps]
            assert not missing, missing
    finally:
        sim.stop()
