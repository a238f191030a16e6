"""`python -m lbd_recorder COMMAND ...`: the package's offline commands without `ros2 run`
(recover, train, evaluate)."""
import sys


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"recover": "lbd_recorder.recover", "train": "lbd_recorder.train", "evaluate": "lbd_recorder.evaluate"}
    if not argv or argv[0] not in commands:
        print(f"usage: python -m lbd_recorder {{{','.join(commands)}}} ...", file=sys.stderr)
        return 2
    import importlib
    return importlib.import_module(commands[argv[0]]).main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
