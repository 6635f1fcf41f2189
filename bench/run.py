"""The benchmark harness: `python -m bench` (or `make bench`).

    python -m bench [--device NAME ...] [--suite NAME ...] [--quick] [--no-report]

--device   an OpenCL device or platform name substring (repeatable); default:
           every OpenCL device found, one after the other
--suite    accuracy, throughput, endtoend, scaling, stages, resources (repeatable);
           default: all
--quick    small sizes and few repeats (the whole run in a few minutes
           on a 2-core machine); every record says so
--results  a folder for the results, their images and a REPORT.md of them
           (default: bench/; README.md is then left alone): for trial runs
           that must not replace the committed results
Results go to bench/results/<device>.json (suites of a run replace those of
an earlier run, other suites are kept); bench/REPORT.md, its plots and the
Benchmarks section of README.md are then regenerated from every results file.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SUITES = ("accuracy", "throughput", "endtoend", "scaling", "raster", "stages", "resources", "specialize", "batch")


@dataclass
class Context:
    """What a suite gets: the renderer on its device, the run's mode, a bar."""
    renderer: object
    device: object
    quick: bool
    env: dict
    image_dir: Path
    notes: list = field(default_factory=list)
    renderers: dict = field(default_factory=dict)     # by rasterizer, for suites that compare them

    def bar(self, total, label):
        from .progress import bar
        return bar(total, label)


def _suite_module(name):
    import importlib
    return importlib.import_module(f"bench.suites.{name}")


def _json_default(obj):
    import numpy as np
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def load_results(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def run_device(device, suites, quick, argv, results=RESULTS, images=HERE / "images") -> Path:
    from . import common
    renderer = common.KernelTimer(device)
    env = common.environment(device, argv, quick)
    slug = common.device_slug(device)
    path = results / f"{slug}.json"
    data = load_results(path)
    data["device"] = env["device"]
    data["slug"] = slug
    data.setdefault("suites", {})
    ctx = Context(renderer=renderer, device=device, quick=quick, env=env,
                  image_dir=images / slug)
    print(f"== {env['device']} on {env['platform']} ({env['platform_version']}; driver "
          f"{env['driver_version']}), {'quick' if quick else 'full'} run", file=sys.stderr)
    for name in suites:
        t0 = time.perf_counter()
        try:
            result = _suite_module(name).run(ctx)
            status = "ok"
        except Exception as exc:          # one failing suite must not lose the others
            traceback.print_exc()
            result = {"error": f"{type(exc).__name__}: {exc}"}
            status = "failed"
        result["env"] = env
        result["suite_seconds"] = time.perf_counter() - t0
        data["suites"][name] = result
        results.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1, default=_json_default, allow_nan=True) + "\n")
        print(f"   {name}: {status} in {result['suite_seconds']:.1f} s", file=sys.stderr)
    return path


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", default=None,
                        help="OpenCL device or platform name substring (repeatable; default: every device)")
    parser.add_argument("--suite", action="append", choices=SUITES, default=None,
                        help="suite to run (repeatable; default: all)")
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats (about 2 minutes)")
    parser.add_argument("--no-report", action="store_true", help="do not regenerate REPORT.md and README")
    parser.add_argument("--report-only", action="store_true", help="only regenerate the report from results/")
    parser.add_argument("--results", type=Path, default=None,
                        help="folder for results/, images/ and REPORT.md instead of bench/ (README untouched)")
    args = parser.parse_args(argv)
    base = args.results.resolve() if args.results else HERE
    t0 = time.perf_counter()
    if not args.report_only:
        from clshade.device import all_devices, find_device
        devices = [find_device(d) for d in args.device] if args.device else all_devices()
        suites = args.suite or list(SUITES)
        for device in devices:
            try:
                run_device(device, suites, args.quick, argv, base / "results", base / "images")
            except Exception:
                traceback.print_exc()
                print(f"device {device.name.strip()}: failed, continuing with the next", file=sys.stderr)
    if not args.no_report:
        from . import report
        report.write_all(base, readme=args.results is None)
    print(f"bench: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    if not __package__:                    # run as a file: python bench/run.py
        sys.path.insert(0, str(HERE.parent))
        from bench.run import main as package_main
        raise SystemExit(package_main())
    raise SystemExit(main())
