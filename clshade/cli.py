"""Command line: ``clshade devices`` and ``clshade demo``."""
from __future__ import annotations

import argparse
import sys

from .errors import DeviceError, ValidationError


def _devices(_args) -> int:
    from .device import all_devices, describe, find_device
    default = find_device()
    for d in all_devices():
        mark = "*" if d == default else " "
        fp64 = "fp64" if d.double_fp_config else "no fp64"
        print(f"{mark} {describe(d)}; {d.max_compute_units} compute units, "
              f"{d.global_mem_size // 2**20} MiB, {fp64}")
    print("* = default (set CLSHADE_DEVICE to a name substring to choose another)")
    return 0


def _demo(args) -> int:
    from .demo import main as demo_main
    return demo_main(args.rest)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="clshade", description="Deferred shading on OpenCL.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("devices", help="list OpenCL devices").set_defaults(func=_devices)
    demo = sub.add_parser("demo", help="render the demo scene in all modes (see python -m clshade.demo -h)")
    demo.add_argument("rest", nargs=argparse.REMAINDER)
    demo.set_defaults(func=_demo)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValidationError, DeviceError) as exc:
        print(f"clshade: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
