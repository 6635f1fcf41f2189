"""Suite antialias: what supersampling costs and buys (issue 16).

The demo scene (silhouettes against the background and between objects) at
1, 4, 9 and 16 samples per pixel (ordered grids, clshade.antialias), per-pixel
Phong and flat.  Error: RMS of the displayed RGB (clamped) over the edge
pixels (those whose 64 samples do not all see one object) against a
64-sample reference (an 8x8 ordered grid, box-filtered on the host).  Time:
median whole-frame wall clock after a warm-up; memory: host bytes per sample
and per frame (clshade.antialias.bytes_per_sample).
Target: samples=4 at most half the edge error of samples=1, at a frame time of
at most 4.5x."""
from __future__ import annotations

import time

import numpy as np

from clshade import antialias
from clshade.demo import demo_scene

from .. import common

NAME = "antialias"
SHADINGS = ("phong", "flat")


def run(ctx) -> dict:
    (w, h), repeats = ((240, 135), 3) if ctx.quick else ((480, 270), 5)
    scene = demo_scene()
    bar = ctx.bar(len(SHADINGS) * (1 + len(antialias.SAMPLE_COUNTS)), NAME)
    rows = []
    for shading in SHADINGS:
        big = ctx.renderer.render(scene, 8 * w, 8 * h, shading=shading)
        reference = antialias.box_resolve(np.clip(big.color, 0, 1), 8)
        edges = antialias.edge_pixels(big.gbuffer, 8)
        del big
        bar.advance(f"{shading} reference")
        base = None
        for n in antialias.SAMPLE_COUNTS:
            ctx.renderer.render(scene, w, h, shading=shading, samples=n)               # warm-up (builds)
            frames, cpu = [], []
            for _ in range(repeats):
                # process CPU time too (the rasterizer's and PoCL's threads are this process's): on a
                # shared machine it moves far less with the load than the wall clock does
                c0 = time.process_time()
                frames.append(ctx.renderer.render(scene, w, h, shading=shading, samples=n))
                cpu.append(time.process_time() - c0)
            frame_s = common.median([f.timings["total"] for f in frames])
            cpu_s = min(cpu)
            error = antialias.edge_error(frames[-1].color, reference, edges)
            if base is None:
                base = (frame_s, error, cpu_s)
            per = antialias.bytes_per_sample(frames[-1].precision)
            rows.append({"shading": shading, "samples": n, "frame_ms": frame_s * 1e3,
                         "kernel_ms": common.median([f.timings["kernel"] for f in frames]) * 1e3,
                         "resolve_ms": common.median([f.timings["resolve"] for f in frames]) * 1e3,
                         "edge_rmse": error, "error_vs_1": error / base[1] if base[1] else float("nan"),
                         "time_vs_1": frame_s / base[0], "cpu_ms": cpu_s * 1e3, "cpu_vs_1": cpu_s / base[2],
                         "bytes_per_sample": per,
                         "frame_mib": per * n * w * h / 2 ** 20})
            bar.advance(f"{shading} {n} samples")
    bar.close()
    return {"size": [w, h], "repeats": repeats, "edge_pixels": int(edges.sum()), "rows": rows,
            "markdown": markdown(rows), "plot": _plot(rows, ctx.image_dir)}


def markdown(rows) -> str:
    lines = ["| shading | samples | frame ms | CPU ms (min) | resolve ms | edge RMSE | error / 1 sample | "
             "time / 1 sample | CPU / 1 sample | bytes per sample | MiB per frame |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['shading']} | {r['samples']} | {r['frame_ms']:.1f} | {r['cpu_ms']:.1f} | {r['resolve_ms']:.2f} | "
              f"{r['edge_rmse']:.4f} | {r['error_vs_1']:.2f} | {r['time_vs_1']:.2f} | {r['cpu_vs_1']:.2f} | "
              f"{r['bytes_per_sample']} | {r['frame_mib']:.1f} |" for r in rows]
    return "\n".join(lines)


def _plot(rows, image_dir) -> str | None:
    """Edge error against frame time, one curve per shading (antialias.png); its path, or None."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:
        return None
    image_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for shading in SHADINGS:
        rs = [r for r in rows if r["shading"] == shading]
        ax.plot([r["frame_ms"] for r in rs], [r["edge_rmse"] for r in rs], "o-", label=shading)
        for r in rs:
            ax.annotate(f"{r['samples']}", (r["frame_ms"], r["edge_rmse"]), textcoords="offset points",
                        xytext=(4, 4))
    ax.set_xlabel("frame time, ms")
    ax.set_ylabel("edge RMSE vs 64 samples")
    ax.set_yscale("log")
    ax.legend(title="samples per pixel")
    ax.set_title("antialiasing: accuracy vs time")
    fig.tight_layout()
    path = image_dir / "antialias.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path.name           # beside the device's other images
