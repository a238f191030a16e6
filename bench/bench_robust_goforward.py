"""The go-forward robot of Figs. 3.8-3.9 through the nodes (sim, controller, predictor,
correction; separate processes over DDS, the sim stepped one control step at a time, as
tests/test_correction_ros.py does) with each disturbance the robust correction mode is
meant to undo: -1, -2 and -5 speed units on either wheel, and wear on either wheel
(growing to -5 units 30 s after the sim started, tau 3 s). Prints, per case and per
correction mode, how far the robot ends from the straight path's end (one body diameter
is 70 mm) and the final alphas. Nothing is asserted; tests/test_robust_correction_ros.py
asserts two of these cases.
Usage: source activate.sh && python bench/bench_robust_goforward.py [--modes robust thesis]
"""

import argparse
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402

from anticipation.training import make_anticipation_model  # noqa: E402
from khepera_common.profiles import get_profile  # noqa: E402
from test_correction_ros import BODY, PROFILE, WHEEL_NOISE_SD, run_go_forward, straight_path_end  # noqa: E402

WEAR = {"wear_tau_s": 3.0, "wear_time_to_threshold_s": 30.0}
CASES = {f"{k:g} {w}": ({f"offset_{w}": float(k)}, None) for k in (-1, -2, -5) for w in ("left", "right")}
CASES.update({f"wear {w}": ({}, {f"wear_{w}": -5.0, **WEAR}) for w in ("left", "right")})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", nargs="+", choices=("robust", "thesis"), default=["robust"])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/bench_robust_goforward"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    profile = get_profile(PROFILE).with_changes(wheel_sd_units=WHEEL_NOISE_SD)
    model, mse = make_anticipation_model(args.out / "anticipation.npz", n=600, seed=1, profile=profile)
    end = straight_path_end()
    print(
        f"profile {PROFILE}, wheel sd {WHEEL_NOISE_SD}, anticipation test MSE {mse:.1e} rad^2; "
        f"body diameter {BODY * 1000:.0f} mm"
    )
    print(
        "| case | mode | distance from the straight path's end (mm) | within a body diameter | "
        "alpha_left, alpha_right at the end | steps |"
    )
    print("|---|---|---|---|---|---|")
    for name, (offsets, wear) in CASES.items():
        for mode in args.modes:
            poses, states, _ = run_go_forward(
                model, corrected=True, correction={"mode": mode}, disturbance=wear, **offsets
            )
            miss = float(np.linalg.norm(poses[-1] - end))
            a = (states[-1].alpha_left, states[-1].alpha_right) if states else (np.nan, np.nan)
            print(
                f"| {name} | {mode} | {miss * 1000:.1f} | {'yes' if miss < BODY else 'no'} | "
                f"{a[0]:.2f}, {a[1]:.2f} | {len(states)} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
