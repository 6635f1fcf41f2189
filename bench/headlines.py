"""The headline numbers, each taken from one named measurement of a results
file, with its peer, the peer's settings and its spread; the check that
one configuration measured in two suites agrees; the run-to-run spread of
the headlines over repeated whole runs (`python -m bench --runs N`), with
the prediction interval for a further run that they state.

The report and README print only what these functions return, so every
headline names the record it comes from (`record`: suite, row, key)."""
from __future__ import annotations

import math
import statistics

# Two suites disagreeing by more than this on the same configuration fail
# the consistency check (a warning in the report; an error with --strict).
TOLERANCE = 0.10


def _suite(data, name):
    s = data.get("suites", {}).get(name)
    return None if not s or "error" in s else s


def _row(rows, **match):
    for r in rows or []:
        if all(r.get(k) == v for k, v in match.items()):
            return r
    return None


def _sp(sp, scale=1e3, unit="ms"):
    """'median (IQR x, min–max, n N)' of a common.spread record."""
    if not sp or sp.get("median") is None:
        return "–"
    lo, hi = sp.get("min"), sp.get("max")
    rng = f", {lo * scale:.3g}–{hi * scale:.3g}" if lo is not None and hi is not None else ""
    return f"{sp['median'] * scale:.3g} {unit} (IQR {sp['iqr'] * scale:.2g}{rng}, n {sp['n']})"


def _h(name, value, unit, spread, peer, settings, record):
    return {"name": name, "value": value, "unit": unit, "spread": spread, "peer": peer,
            "settings": settings, "record": record}


def headlines(data) -> list:
    """[{name, value, unit, spread, peer, settings, record}] of one results file."""
    out = []
    tp = _suite(data, "throughput")
    if tp:
        r8 = _row(tp["rows"], lights=8) or {}
        size = f"{tp['size'][0]}x{tp['size'][1]} covered G-buffer, 8 point lights, Blinn-Phong, float"
        if r8.get("kernel_s"):
            out.append(_h("kernel throughput, 8 lights", r8["mpix_light_per_s"], "Mpix·light/s",
                          "kernel " + _sp(r8.get("kernel_spread")), "—", size,
                          "throughput.rows[lights=8].mpix_light_per_s"))
        peers = tp.get("c_peer", {})
        best = r8.get("c_best")
        if best:
            c = peers.get(best, {})
            out.append(_h("kernel vs the fastest C/OpenMP build, 8 lights", r8["vs_c_best"], "×",
                          f"C {_sp(r8.get('c_best_spread'))}; kernel {_sp(r8.get('kernel_spread'))}",
                          f"C/OpenMP `{best}` ({c.get('label')})",
                          f"`{c.get('flags')}`, {c.get('threads')} threads, {c.get('compiler')}; {size}",
                          "throughput.rows[lights=8].vs_c_best"))
        if r8.get("vs_c_kernelpow") is not None:
            c = peers.get("c_kernelpow", {})
            out.append(_h("kernel vs C with the kernel's own maths (no fast-math), 8 lights", r8["vs_c_kernelpow"],
                          "×", f"C {_sp(r8.get('c_kernelpow_spread'))}", "C/OpenMP `c_kernelpow`",
                          f"`{c.get('flags')}`; pixel loop vectorised: "
                          f"{'yes' if c.get('hot_loop_vectorized') else 'no'} (the compiler's report in the JSON)", "throughput.rows[lights=8].vs_c_kernelpow"))
        if r8.get("vs_attainable") is not None:
            peak = tp.get("compute_peak", {})
            roof = tp.get("roofline", {})
            out.append(_h("kernel vs attainable roofline, 8 lights", r8["vs_attainable"], "×",
                          f"achieved {r8['achieved_flops_per_s'] / 1e9:.3g} GFLOP/s (estimated FLOPs)",
                          "FMA microkernel and copy kernels on the device",
                          f"compute peak {peak.get('flops_per_s', 0) / 1e9:.3g} GFLOP/s, copy "
                          f"{roof.get('roofline_bytes_per_s', 0) / 1e9:.3g} GB/s, intensity "
                          f"{r8['intensity_flop_per_byte']:.3g} FLOP/B (estimate), {r8['bound_by']}-bound",
                          "throughput.rows[lights=8].vs_attainable"))
    ee = _suite(data, "endtoend")
    if ee:
        sph = _row(ee["rows"], mesh="sphere") or {}
        tris = sph.get("triangles", "?")
        size = f"{ee['size'][0]}x{ee['size'][1]}, {tris}-triangle sphere"
        vt = sph.get("vtk")
        if vt:
            st = vt.get("vtk_settings", {})
            env = ee.get("env", {})
            out.append(_h("Phong frame vs VTK (VTK ÷ clshade)", vt["vs_vtk"], "×",
                          f"clshade {_sp(vt['clshade'])}; VTK {_sp(vt['vtk'])}",
                          f"VTK {env.get('vtk')} (pyvista {env.get('pyvista')}), "
                          f"{st.get('gl_renderer')}",
                          f"MSAA samples {st.get('multi_samples')}, FXAA {st.get('anti_aliasing')}, back-face culling "
                          f"{'on' if st.get('backface_culling') else 'off'}, renders per frame "
                          f"{vt.get('vtk_renders_per_frame')}; reflect-vector specular on both; {size}; image RMSE "
                          f"{vt['image_vs_clshade']['rmse']:.2g}", "endtoend.rows[mesh=sphere].vtk.vs_vtk"))
            out.append(_h("first frame, clshade / VTK", vt["clshade_first_s"] * 1e3, "ms",
                          f"VTK {vt['vtk_first_s'] * 1e3:.3g} ms (single samples)",
                          "VTK, as above",
                          "clshade: a new Renderer's first frame in the process, kernel build included (PoCL's "
                          "disk cache may hold it); VTK: a new Plotter through its first readback",
                          "endtoend.rows[mesh=sphere].vtk.clshade_first_s, .vtk_first_s"))
        gl = ee.get("moderngl") or {}
        for m in sph.get("moderngl_rows", []):
            if m.get("vs_moderngl") is None:
                continue
            best = m["moderngl"][m["moderngl_best"]]
            out.append(_h(f"Phong frame vs moderngl, {m['lights']} light{'s' if m['lights'] > 1 else ''} "
                          "(moderngl ÷ clshade)", m["vs_moderngl"], "×",
                          f"clshade {_sp(m['clshade'])}; moderngl {_sp(best)}",
                          f"moderngl {gl.get('moderngl')}, {gl.get('gl_renderer')} (Mesa {gl.get('mesa_version')})",
                          f"variant {m['moderngl_best']}, RGBA32F readback, per-fragment Blinn-Phong; {size}",
                          f"endtoend.rows[mesh=sphere].moderngl_rows[lights={m['lights']}].vs_moderngl"))
    ra = _suite(data, "raster")
    if ra:
        # the host rasterizer's compiled back end against the numpy reference (issue 12's targets)
        by_triangles = ra.get("triangles") or {}
        size = by_triangles.get("size") or [1920, 1080]
        r520 = _row(by_triangles.get("rows"), mesh="sphere 520k") or {}
        t4 = ra.get("target_4k_2m") or {}
        for (w, h), row, record in ((size, r520, "raster.triangles.rows[mesh=sphere 520k].numba_speedup"),
                                    ((t4.get("width"), t4.get("height")), t4, "raster.target_4k_2m.numba_speedup")):
            if row.get("numba_speedup") is None:
                continue
            out.append(_h(f"raster, numba vs numpy, {row.get('triangles', '?')}-triangle sphere at {w}x{h}",
                          row["numba_speedup"], "×", f"numba {_sp(row.get('numba'))}; numpy {_sp(row.get('numpy'))}",
                          "clshade's numpy rasterizer (the reference: the same G-buffer bit for bit)",
                          "float32 planes, barycentrics made, the default thread count", record))
    return out


# -- the same configuration in two suites ------------------------------------------
def _stages_phong(data):
    st = _suite(data, "stages")
    if not st:
        return None, None, None
    tables = st.get("tables") or [{"rasterizer": "default", "rows": st.get("rows", [])}]
    # the default rasterizer's table: the one every other suite's frames are made with
    default = (st.get("rasterizers") or {}).get("raster_default")
    table = next((t for t in tables if t.get("rasterizer") == default), tables[0])
    row = _row(table["rows"], shading="phong") or {}
    config = (tuple(st["size"]), st["triangles"])
    return config, row.get("total"), table.get("rasterizer")


def consistency(data) -> list:
    """[(configuration, (record a, spread a), (record b, spread b), relative
    difference of the medians, ok)] for every configuration two suites both
    measure.  "The same" means, explicitly:

    - Phong frame, Blinn specular, float, the key light, the same UV sphere
      and size, the default rasterizer: stages (rows[phong].total) and the
      clshade side of endtoend's 1-light moderngl comparison;
    - Phong frame, reflect-vector specular, same scene: endtoend's
      clshade_phong (timed alone) and the clshade side of its VTK
      comparison (timed in turns with VTK)."""
    out = []
    ee = _suite(data, "endtoend")
    if not ee:
        return out
    sph = _row(ee["rows"], mesh="sphere") or {}
    config, st_total, rasterizer = _stages_phong(data)
    m1 = _row(sph.get("moderngl_rows", []), lights=1) or {}
    if st_total and m1.get("clshade") and config == (tuple(ee["size"]), sph.get("triangles")):
        out.append(_pair(f"Phong (Blinn) frame, {config[0][0]}x{config[0][1]}, {config[1]}-triangle sphere, 1 light",
                         f"stages.tables[rasterizer={rasterizer}].rows[phong].total", st_total,
                         "endtoend.rows[sphere].moderngl_rows[lights=1].clshade", m1["clshade"]))
    if sph.get("clshade_phong") and sph.get("vtk"):
        out.append(_pair(f"Phong (reflect) frame, {ee['size'][0]}x{ee['size'][1]}, {sph['triangles']}-triangle sphere",
                         "endtoend.rows[sphere].clshade_phong", sph["clshade_phong"],
                         "endtoend.rows[sphere].vtk.clshade", sph["vtk"]["clshade"]))
    return out


def _pair(label, a_name, a, b_name, b):
    diff = abs(a["median"] - b["median"]) / min(a["median"], b["median"])
    return label, (a_name, a), (b_name, b), diff, diff <= TOLERANCE


# -- repeated whole runs ---------------------------------------------------------------
# What a headline's run-to-run spread states: a prediction interval for one
# more whole run at this level.  Per headline, 99% rather than 95%: the report
# asks whether a rerun reproduces all of its (about ten) headlines at once.
PREDICTION_LEVEL = 0.99

# Student's t quantiles t(1 - (1 - 0.99) / 2, df) for df = 1..30 (published
# tables; tests/test_bench_report.py integrates the t density to check them).
# Beyond 30 degrees of freedom the normal quantile is within 3% of t.
T_QUANTILE_99 = (63.657, 9.925, 5.841, 4.604, 4.032, 3.707, 3.499, 3.355, 3.250, 3.169,
                 3.106, 3.055, 3.012, 2.977, 2.947, 2.921, 2.898, 2.878, 2.861, 2.845,
                 2.831, 2.819, 2.807, 2.797, 2.787, 2.779, 2.771, 2.763, 2.756, 2.750)
NORMAL_QUANTILE_99 = 2.576

# The least number of runs that state an interval: with two, t(df = 1) makes
# it some 60 times their difference, which states nothing.
LEAST_RUNS = 3


def prediction_interval(values: list) -> tuple | None:
    """(low, high): where one more run's value of a headline falls with
    probability PREDICTION_LEVEL, from its values in earlier runs (all
    positive), or None with fewer than LEAST_RUNS of them.

    A headline is a time, a throughput or a ratio of times; run-to-run
    noise on a shared machine scales them (a slower machine slows a run
    by a factor), so the interval is the normal-theory prediction
    interval of the logarithms: mean +- t(df = n - 1) * sd * sqrt(1 + 1/n),
    taken back with exp.  It assumes runs are independent draws of one
    distribution: a machine that drifts during the day breaks that, and
    the check below says so when it does."""
    if len(values) < LEAST_RUNS or min(values) <= 0:
        return None
    logs = [math.log(v) for v in values]
    n = len(logs)
    mean = statistics.fmean(logs)
    sd = statistics.stdev(logs)
    t = T_QUANTILE_99[n - 2] if n - 1 <= len(T_QUANTILE_99) else NORMAL_QUANTILE_99
    half = t * sd * math.sqrt(1.0 + 1.0 / n)
    return math.exp(mean - half), math.exp(mean + half)


def reproduced(values: list) -> bool | None:
    """Whether the last run's value lies within the prediction interval
    that the runs before it state (prediction_interval), None when they
    are too few to state one.  The last run is not used to make the
    interval it is checked against."""
    interval = prediction_interval(values[:-1])
    if interval is None:
        return None
    return interval[0] <= values[-1] <= interval[1]


def run_to_run(runs: list) -> list:
    """[(headline name, unit, [value per run], median, min, max, spread as a
    share of the median, prediction interval for one more run from all of
    them or None)] over the results of repeated whole runs, in run order."""
    by_name: dict = {}
    for data in runs:
        for h in headlines(data):
            by_name.setdefault(h["name"], (h["unit"], []))[1].append(h["value"])
    out = []
    for name, (unit, values) in by_name.items():
        med = statistics.median(values)
        out.append((name, unit, values, med, min(values), max(values),
                    (max(values) - min(values)) / med if med else None, prediction_interval(values)))
    return out
