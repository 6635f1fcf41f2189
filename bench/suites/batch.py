"""Suite batch: frames per second of many frames (clshade.batch.render_many).

separate:  the same frames as separate `clshade render` processes, one per
           frame (a new interpreter, Renderer, kernel build and scene read
           each time): the baseline a batch is compared with;
pool:      render_many on a local process pool of 1 and of 2 workers;
           fps over the whole run (worker start included) and in steady
           state (from the first frame back to the last);
dask:      the same on a Dask LocalCluster of 2 worker processes (one thread
           each), when dask[distributed] is installed; overhead per frame =
           steady-state seconds per frame on Dask minus the local pool's;
           the pool's 1 and 2 workers and Dask run interleaved, repeats
           times each (the cluster made once, before the first): each value
           is the median over the repeats, each ratio and the overhead the
           median of the repeats' own (a shared machine's load changes from
           one run to the next), with its range; the pool's first run in
           the bench's process starts multiprocessing's fork server, the later
           ones find it started (what a second batch in one process gets);
cold:      the same local batch at 1 and 2 workers, each in a new interpreter
           (what `clshade animate` gets: the fork server started for it),
           interleaved, cold_repeats times each, timed from the jobs made;
bound:     one process's stage timings of a frame: the serial per-frame
           Python (plan, tiles, upload, download and the rest of total)
           against raster and shade, which already use both cores.
The frames are orbit frames of scenes/demo.toml at 640x480 (Phong).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAME = "batch"
ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenes" / "demo.toml"
FULL = {"frames": 120, "separate": 8, "size": (640, 480), "repeats": 5, "cold_repeats": 3}
QUICK = {"frames": 24, "separate": 4, "size": (640, 480), "repeats": 2, "cold_repeats": 1}

_COLD = """
import json, sys, time
from bench.suites.batch import _batch
from clshade import animate
jobs = animate.orbit(sys.argv[1], int(sys.argv[2]), width=int(sys.argv[3]), height=int(sys.argv[4]))
print(json.dumps(_batch(jobs, workers=int(sys.argv[5]))))
"""


def _cold(workers, frames, size) -> dict:
    """One batch in a new interpreter (the fork server not started yet)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    done = subprocess.run([sys.executable, "-c", _COLD, str(DEMO), str(frames), str(size[0]), str(size[1]),
                           str(workers)], check=True, env=env, capture_output=True, text=True, cwd=ROOT)
    import json
    return json.loads(done.stdout.strip().splitlines()[-1])


def _separate(n, size) -> dict:
    """n separate `clshade render` processes, one after the other."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for i in range(n):
            subprocess.run([sys.executable, "-m", "clshade.cli", "render", str(DEMO), "-o",
                            str(Path(tmp) / f"{i}.png"), "--size", f"{size[0]}x{size[1]}"],
                           check=True, env=env, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - t0
    return {"frames": n, "seconds": seconds, "fps": n / seconds}


def _batch(jobs, **kwargs) -> dict:
    """render_many over jobs: fps overall and in steady state (after the first frame)."""
    from clshade.batch import render_many
    t0 = time.perf_counter()
    first = None
    n = 0
    for _ in render_many(jobs, progress=False, **kwargs):
        n += 1
        if first is None:
            first = time.perf_counter()
    end = time.perf_counter()
    steady = (end - first) / (n - 1) if n > 1 else float("nan")
    return {"frames": n, "seconds": end - t0, "fps": n / (end - t0), "first_frame_s": first - t0,
            "steady_s_per_frame": steady, "steady_fps": 1.0 / steady}


def _bound(renderer, jobs, frames: int = 24) -> dict:
    """Stage timings of frames rendered in this process (after a warm-up):
    medians of each stage and of each frame's own serial part (total less
    raster and shade), and the cores a frame keeps busy (process CPU time
    over wall time, PoCL's threads included), which bounds what 2 workers
    can gain on 2 cores: 2 / cores_per_frame."""
    from clshade.batch import resolve
    timings, serial, cores = [], [], []
    for i, job in enumerate((jobs * (frames // len(jobs) + 2))[:frames + 1]):
        scene, w, h, kw = resolve(job)
        c0, t0 = time.process_time(), time.perf_counter()
        t = renderer.render(scene, w, h, **kw).timings
        c1, t1 = time.process_time(), time.perf_counter()
        if i == 0:
            continue                      # the warm-up
        timings.append(t)
        serial.append(t["total"] - t["raster"] - t["shade"])
        cores.append((c1 - c0) / (t1 - t0))
    t = {k: float(np.median([f[k] for f in timings])) for k in timings[0]}
    s, c = float(np.median(serial)), float(np.median(cores))
    return {"median_timings_s": t, "frames": frames, "parallel_s": t["raster"] + t["shade"], "serial_python_s": s,
            "serial_fraction": float(np.median([x / f["total"] for x, f in zip(serial, timings)])),
            "cores_per_frame": c, "workers2_bound": 2.0 / max(c, 1.0),
            "note": "raster (numba, threads) and shade (PoCL, all cores) are the parallel part; the rest of "
                    "total is serial Python per frame; cores_per_frame = process CPU time / wall time of a frame"}


def _median_run(runs: list) -> dict:
    """One run's fields as medians over runs (same keys), with the runs themselves."""
    out = {k: float(np.median([r[k] for r in runs])) for k in runs[0] if k != "frames"}
    out["frames"] = runs[0]["frames"]
    out["repeats"] = len(runs)
    out["fps_range"] = [min(r["fps"] for r in runs), max(r["fps"] for r in runs)]
    out["runs"] = runs
    return out


def _paired(values: list) -> dict:
    """Median and range of per-repeat values."""
    return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values)),
            "values": [float(v) for v in values]}


def run(ctx) -> dict:
    import contextlib
    from clshade import animate
    from clshade.render import Renderer
    cfg = QUICK if ctx.quick else FULL
    w, h = cfg["size"]
    jobs = animate.orbit(str(DEMO), cfg["frames"], width=w, height=h)
    bar = ctx.bar(5 + cfg["repeats"], NAME)
    out = {"frames": cfg["frames"], "size": [w, h], "cpus": os.cpu_count(), "repeats": cfg["repeats"],
           "caveat": "wall-clock times on a machine that may be shared with other work"}
    out["bound"] = _bound(ctx.renderers.get("numba") or Renderer(), jobs)
    bar.advance("bound")
    out["separate"] = _separate(cfg["separate"], (w, h))
    bar.advance("separate")
    try:
        import distributed
    except ImportError:
        distributed = None
        out["dask"] = {"skipped": "dask[distributed] is not installed (pip install 'clshade[dask]')"}
    runs = {"1": [], "2": [], "dask": []}
    with contextlib.ExitStack() as stack:
        client = None
        if distributed is not None:
            import logging
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster))
        for rep in range(cfg["repeats"]):
            runs["1"].append(_batch(jobs, workers=1))
            runs["2"].append(_batch(jobs, workers=2))
            if client is not None:
                runs["dask"].append(_batch(jobs, client=client))
            bar.advance(f"repeat {rep + 1}")
    out["pool"] = {n: _median_run(runs[n]) for n in ("1", "2")}
    cold = {"1": [], "2": []}
    for _ in range(cfg["cold_repeats"]):
        for n in cold:
            cold[n].append(_cold(int(n), cfg["frames"], (w, h)))
    out["cold"] = {n: _median_run(cold[n]) for n in cold}
    out["cold"]["workers2_vs_1"] = _paired([b["fps"] / a["fps"] for a, b in zip(cold["1"], cold["2"])])
    bar.advance("cold")
    p1, p2 = runs["1"], runs["2"]
    out["ratios"] = {"batch1_vs_separate": out["pool"]["1"]["fps"] / out["separate"]["fps"],
                     "workers2_vs_1": float(np.median([b["fps"] / a["fps"] for a, b in zip(p1, p2)])),
                     "workers2_vs_1_steady": float(np.median([b["steady_fps"] / a["steady_fps"]
                                                              for a, b in zip(p1, p2)]))}
    out["ratio_ranges"] = {"workers2_vs_1": _paired([b["fps"] / a["fps"] for a, b in zip(p1, p2)]),
                           "workers2_vs_1_steady": _paired([b["steady_fps"] / a["steady_fps"]
                                                            for a, b in zip(p1, p2)])}
    if runs["dask"]:
        out["dask"] = _median_run(runs["dask"])
        over = _paired([1e3 * (d["steady_s_per_frame"] - b["steady_s_per_frame"]) for d, b in zip(runs["dask"], p2)])
        out["dask"]["overhead_ms_per_frame"] = over["median"]
        out["dask"]["overhead_ms_per_frame_range"] = over
    bar.advance("dask")
    bar.advance("done")
    bar.close()
    return out


if __name__ == "__main__":     # python -m bench.suites.batch [--quick]: this suite alone, printed
    import json

    class _Ctx:
        quick = "--quick" in sys.argv
        renderers: dict = {}

        @staticmethod
        def bar(total, label):
            class B:
                def advance(self, text=""):
                    print(f"{label}: {text}", file=sys.stderr)

                def close(self):
                    pass
            return B()

    print(json.dumps(run(_Ctx()), indent=1))
