"""The benchmark harness: `python -m bench` (or `make bench`).

    python -m bench [--device NAME ...] [--suite NAME ...] [--quick] [--runs N] [--strict] [--no-report]
                    [--no-tuning] [--results DIR]

--device   an OpenCL device or platform name substring (repeatable), or all;
           default (and all): every OpenCL device found but simulators
           (Oclgrind), one after the other
--suite    accuracy, throughput, endtoend, scaling, stages, resources (repeatable);
           default: all
--quick    small sizes and few repeats (the whole run in a few minutes
           on a 2-core machine); every record says so
--runs N   the whole bench N times in a row (default 1): runs 1 .. N-1 into
           runs/<k>/, the last as usual (and copied to runs/<N>/); the report
           adds each headline's run-to-run spread
--strict   exit 1 when one configuration measured by two suites differs by
           more than 10 % (bench/headlines.py); without it, the report flags it
--no-tuning  skip the per-device tuning measurement that runs before a
           device's suites (bench/tuning.py: the library default target
           against alternatives one field away; recorded as "tuning")
--results  a folder for the results, their images and a REPORT.md of them
           (default: bench/; README.md is then left alone): for trial runs
           that must not replace the committed results
A full run of every suite takes about 8-10 minutes per device on an idle
2-core machine (an estimate from the suites' frame counts; each suite's
wall time is recorded as suite_seconds and listed in the report), --runs 3
three times that; --quick about 2 minutes.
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

from clshade import atomicio

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SUITES = ("accuracy", "throughput", "endtoend", "scaling", "raster", "stages", "resources", "specialize", "shadows", "antialias", "batch")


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


def _write_results(path: Path, data: dict) -> None:
    """A device's results file, written atomically: a bench stopped mid-write leaves the file
    it had (the report reads every results file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomicio.write_text(path, json.dumps(data, indent=1, default=_json_default, allow_nan=True) + "\n",
                        name="results file")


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


def run_device(device, suites, quick, argv, results=RESULTS, images=HERE / "images", tune=True) -> Path:
    from . import common
    renderer = common.KernelTimer(device)
    env = common.environment(device, argv, quick)
    env["target"] = renderer.target.as_dict()      # the per-device choices the numbers were made with
    slug = common.device_slug(device)
    path = results / f"{slug}.json"
    data = load_results(path)
    data["device"] = env["device"]
    data["slug"] = slug
    data.setdefault("suites", {})
    ctx = Context(renderer=renderer, device=device, quick=quick, env=env,
                  image_dir=images / slug)
    from . import rasterizers
    rasterizers.raster_backends()       # compiled backends ready before anything is timed
    print(f"== {env['device']} on {env['platform']} ({env['platform_version']}; driver "
          f"{env['driver_version']}), {'quick' if quick else 'full'} run", file=sys.stderr)
    if tune:
        # the per-device choices, measured (bench/tuning.py); the suites keep the library default
        from . import tuning
        t0 = time.perf_counter()
        try:
            data["tuning"] = tuning.tune(device, quick)
        except Exception as exc:
            traceback.print_exc()
            data["tuning"] = {"error": f"{type(exc).__name__}: {exc}"}
        data["tuning"]["env"] = env
        data["tuning"]["seconds"] = time.perf_counter() - t0
        env["tuning_choice"] = data["tuning"].get("choice")
        _write_results(path, data)
        print(f"   tuning: {tuning.outcome(data['tuning'])} in {data['tuning']['seconds']:.1f} s", file=sys.stderr)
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
        _write_results(path, data)
        print(f"   {name}: {status} in {result['suite_seconds']:.1f} s", file=sys.stderr)
    return path


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", default=None,
                        help="OpenCL device or platform name substring, or all (repeatable; default: every "
                             "device but simulators)")
    parser.add_argument("--suite", action="append", choices=SUITES, default=None,
                        help="suite to run (repeatable; default: all)")
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats (about 2 minutes)")
    parser.add_argument("--no-report", action="store_true", help="do not regenerate REPORT.md and README")
    parser.add_argument("--no-tuning", action="store_true",
                        help="skip the per-device tuning measurement (bench/tuning.py)")
    parser.add_argument("--report-only", action="store_true", help="only regenerate the report from results/")
    parser.add_argument("--runs", type=int, default=1,
                        help="repeat the whole bench N times; the report shows the run-to-run spread")
    parser.add_argument("--strict", action="store_true",
                        help="fail when one configuration differs by more than 10%% between suites")
    parser.add_argument("--results", type=Path, default=None,
                        help="folder for results/, images/ and REPORT.md instead of bench/ (README untouched)")
    args = parser.parse_args(argv)
    base = args.results.resolve() if args.results else HERE
    t0 = time.perf_counter()
    if not args.report_only:
        from . import common
        devices = common.bench_devices(args.device)
        suites = args.suite or list(SUITES)
        runs = max(args.runs, 1)
        for k in range(1, runs + 1):
            # earlier runs of a repeated bench to runs/<k>/, the last one where a single run goes
            folder = base if k == runs else base / "runs" / str(k)
            if runs > 1:
                print(f"== run {k} of {runs}", file=sys.stderr)
            for device in devices:
                try:
                    path = run_device(device, suites, args.quick, argv, folder / "results", folder / "images",
                                      tune=not args.no_tuning)
                    if runs > 1 and k == runs:
                        import shutil
                        (base / "runs" / str(k) / "results").mkdir(parents=True, exist_ok=True)
                        shutil.copy(path, base / "runs" / str(k) / "results" / path.name)
                except Exception:
                    traceback.print_exc()
                    print(f"device {device.name.strip()}: failed, continuing with the next", file=sys.stderr)
    status = 0
    if not args.no_report:
        from . import report
        disagreements = report.write_all(base, readme=args.results is None)
        if disagreements:
            print(f"bench: {disagreements} configuration(s) differ by more than 10% between suites "
                  "(REPORT.md, 'Same configuration, two suites')", file=sys.stderr)
            status = 1 if args.strict else 0
    print(f"bench: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return status


if __name__ == "__main__":
    if not __package__:                    # run as a file: python bench/run.py
        sys.path.insert(0, str(HERE.parent))
        from bench.run import main as package_main
        raise SystemExit(package_main())
    raise SystemExit(main())
