"""`python -m lbd_training COMMAND ...`: the package's commands without `ros2 run`
(train, evaluate)."""

import importlib
import sys

COMMANDS = {"train": "lbd_training.train", "evaluate": "lbd_training.evaluate"}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: python -m lbd_training {{{','.join(COMMANDS)}}} ...", file=sys.stderr)
        return 2
    return importlib.import_module(COMMANDS[argv[0]]).main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
