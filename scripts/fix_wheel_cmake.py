"""Rewrite the build-machine paths that the ros-jazzy-* wheels hard-code in their CMake exports.

The wheels' share/*/cmake/export_*__rosidl_generator_pyExport.cmake files list
/opt/python/cp311-cp311/include/python3.11 and the numpy include dir of the machine that
built the wheels. CMake refuses them ("includes non-existent path"), so interface
packages (khepera_msgs) cannot be generated. We point them at this interpreter's include
dir and numpy.get_include(). Idempotent: a file already fixed is left alone.
"""

import argparse
import pathlib
import sys
import sysconfig

import numpy

WHEEL_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
WHEEL_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def fix_file(path: pathlib.Path, py_include: str, np_include: str) -> bool:
    text = path.read_text()
    new = text.replace(WHEEL_PY_INCLUDE, py_include).replace(WHEEL_NUMPY_INCLUDE, np_include)
    if new == text:
        return False
    path.write_text(new)
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("prefix", help="the virtual environment's prefix")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    share = pathlib.Path(args.prefix) / "share"
    if not share.is_dir():
        print(f"fix_wheel_cmake: no share/ folder under {args.prefix}", file=sys.stderr)
        return 1
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    fixed = [p for p in share.glob("*/cmake/*.cmake") if fix_file(p, py_include, np_include)]
    if fixed or not args.quiet:
        print(f"fix_wheel_cmake: rewrote {len(fixed)} CMake files under {share}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
