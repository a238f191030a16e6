"""`python -m lbd_recorder recover ...`: the package's offline command without `ros2 run`.

Training and evaluation are in lbd_training (`python -m lbd_training train|evaluate`), which
needs the simulator; this package installs on a robot machine without it."""

import sys

MOVED = {"train", "evaluate"}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in MOVED:
        print(
            f"lbd_recorder: '{argv[0]}' is in the lbd_training package: "
            f"python -m lbd_training {argv[0]} ...  (or ros2 run lbd_training {argv[0]} ...)",
            file=sys.stderr,
        )
        return 2
    if not argv or argv[0] != "recover":
        print("usage: python -m lbd_recorder recover ...", file=sys.stderr)
        return 2
    from lbd_recorder.recover import main as recover

    return recover(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
