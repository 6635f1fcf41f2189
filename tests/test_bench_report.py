"""The benchmark report across devices (bench/report.py) and the tuning's
candidates (bench/tuning.py), on results files written here by hand: one
row per device, PoCL's first, ratios taken against PoCL's kernel, the
cross-device plot written, the tuning table naming the fastest candidate."""
from __future__ import annotations

import math

import numpy as np
import pytest

from clshade.target import Target

report = pytest.importorskip("bench.report")
tuning = pytest.importorskip("bench.tuning")


def _spread(seconds):
    return {"n": 7, "median": seconds, "iqr": seconds / 10, "q1": seconds, "q3": seconds, "min": seconds,
            "max": seconds, "samples": [seconds] * 7}


def _results(slug, device, kernel_8, target, tuning_record=None, cpu="CPU A"):
    env = {"device": device, "platform": slug.split("-")[0], "platform_version": "1.0", "target": target,
           "quick": False, "cpu_model": cpu}
    rows = [{"lights": n, "width": 1920, "height": 1080, "pixels": 1920 * 1080, "kernel_s": kernel_8 * n / 8,
             "kernel_spread": _spread(kernel_8 * n / 8), "mpix_light_per_s": 1920 * 1080 * n / (kernel_8 * n / 8) / 1e6}
            for n in (1, 8, 64)]
    stage = {"shading": "phong", "total_s": 0.1, "raster_s": 0.05, "upload_s": 0.01, "shade_s": 0.03,
             "download_s": 0.005}
    data = {"slug": slug, "device": device,
            "suites": {"throughput": {"env": env, "size": [1920, 1080], "rows": rows},
                       "stages": {"env": env, "size": [1920, 1080], "triangles": 518396,
                                  "rows": [stage], "tables": [{"rasterizer": "numba", "rows": [stage]}]}}}
    if tuning_record:
        data["tuning"] = tuning_record
    return data


def _tuning(default_ms, other_ms):
    t = Target(points_per_item=16).as_dict()
    return {"scene": "s", "size": [960, 540], "timing": "t", "rounds": 7, "max_abs_diff_allowed": 1e-5,
            "note": "n", "choice": "8 points per work-item" if other_ms < default_ms else "library default",
            "default_is_choice": other_ms >= default_ms, "choice_vs_default": min(other_ms / default_ms, 1.0),
            "candidates": [{"name": "library default", "target": t, "spread": _spread(default_ms / 1e3),
                            "vs_default": 1.0, "max_abs_diff_vs_default": 0.0},
                           {"name": "8 points per work-item", "target": {**t, "points_per_item": 8},
                            "spread": _spread(other_ms / 1e3), "vs_default": other_ms / default_ms,
                            "max_abs_diff_vs_default": 0.0}]}


def test_one_row_per_device_pocl_first_and_its_ratio(tmp_path):
    pocl = _results("pocl-cpu", "PoCL CPU", 0.020, Target(points_per_item=8, portable=False).as_dict())
    intel = _results("intel-r-cpu", "Intel CPU", 0.025, Target(points_per_item=16).as_dict(), _tuning(25, 24))
    rows = report.device_rows([intel, pocl])
    assert [r[0] for r in rows] == ["PoCL CPU", "Intel CPU"]
    col = report.DEVICES_HEADER.index("8 lights vs PoCL")
    assert rows[0][col] == "1.00×" and rows[1][col] == "0.80×"          # 20 ms / 25 ms
    assert "16/item, portable" in rows[1][report.DEVICES_HEADER.index("target (library default)")]
    tuned = report.DEVICES_HEADER.index("tuning (8 lights)")
    assert "8 points per work-item" in rows[1][tuned] and rows[0][tuned] == "not run"
    assert report.devices_plot([intel, pocl], tmp_path / "devices.png")
    assert (tmp_path / "devices.png").stat().st_size > 1000


def test_each_device_row_says_when_its_suites_ran_and_which():
    # rows from older runs, or from a run of a few suites, sit beside new full ones
    old = _results("pocl-cpu", "PoCL CPU", 0.020, Target(portable=False).as_dict())
    for name, day in (("throughput", "2026-12-15T10:00:00+00:00"), ("stages", "2026-12-16T09:00:00+00:00")):
        old["suites"][name]["env"] = {**old["suites"][name]["env"], "date": day}
    undated = _results("intel-r-cpu", "Intel CPU", 0.025, Target().as_dict())
    col = report.DEVICES_HEADER.index("measured")
    rows = report.device_rows([old, undated])
    assert rows[0][col] == "2026-12-15 to 2026-12-16; suites: throughput, stages"
    assert rows[1][col] == "date not recorded; suites: throughput, stages"


def test_each_device_is_compared_with_pocl_on_its_own_cpu():
    """Results files of two machines side by side: a device's 'vs PoCL' is
    PoCL's kernel on the same CPU over its own, and none where that CPU has
    no PoCL results."""
    files = [_results("pocl-a", "PoCL A", 0.020, Target(portable=False).as_dict(), cpu="CPU A"),
             _results("intel-r-a", "Intel A", 0.025, Target().as_dict(), cpu="CPU A"),
             _results("pocl-b", "PoCL B", 0.050, Target(portable=False).as_dict(), cpu="CPU B"),
             _results("intel-r-b", "Intel B", 0.040, Target().as_dict(), cpu="CPU B"),
             _results("intel-r-c", "Intel C", 0.010, Target().as_dict(), cpu="CPU C")]
    col = report.DEVICES_HEADER.index("8 lights vs PoCL")
    got = {r[0]: r[col] for r in report.device_rows(files)}
    assert got == {"PoCL A": "1.00×", "PoCL B": "1.00×", "Intel A": "0.80×", "Intel B": "1.25×", "Intel C": "–"}


def test_the_devices_section_and_the_tuning_table(tmp_path):
    pocl = _results("pocl-cpu", "PoCL CPU", 0.020, Target(portable=False).as_dict())
    intel = _results("intel-r-cpu", "Intel CPU", 0.025, Target(points_per_item=16).as_dict(), _tuning(25, 30))
    md = "\n".join(report.devices_section([intel, pocl], tmp_path))
    assert "## Devices" in md and "images/devices.png" in md and (tmp_path / "images" / "devices.png").exists()
    assert md.index("| PoCL CPU") < md.index("| Intel CPU")
    tn = "\n".join(report.tuning_section(intel))
    assert "library default (chosen)" in tn and "1.20×" in tn        # 30 ms / 25 ms
    assert "The library default was the fastest candidate." in tn
    assert report.tuning_section(pocl) == []


def test_tuning_candidates_are_one_field_from_the_default():
    default = Target(points_per_item=16, portable=True, pow="poly")
    cands = tuning.candidates(default)
    assert cands["library default"] == {}
    assert {tuple(c) for name, c in cands.items() if name != "library default"} == {
        ("points_per_item",), ("pow",), ("portable",), ("stream_stores",), ("work_group",)}
    widths = sorted(c["points_per_item"] for c in cands.values() if "points_per_item" in c)
    assert widths == [1, 8]
    for changes in cands.values():
        default.replace(**changes)        # every candidate is a valid target


def test_tuning_rounds_rotate_the_order_and_survive_no_buildable_candidate():
    calls = []

    def launch(name):
        return lambda: calls.append(name) or 0.001
    rounds = []
    times = tuning.timed_in_turns({n: launch(n) for n in "abc"}, 4, rounds.append)
    assert calls == list("abc" "bca" "cab" "abc") and rounds == [0, 1, 2, 3]
    assert {n: len(t) for n, t in times.items()} == {"a": 4, "b": 4, "c": 4}
    rounds.clear()
    assert tuning.timed_in_turns({}, 3, rounds.append) == {} and rounds == [0, 1, 2]


def test_the_tuning_table_when_no_candidate_built():
    record = {**_tuning(25, 30), "choice": None, "default_is_choice": False, "choice_vs_default": None,
              "candidates": [{"name": "library default", "target": Target().as_dict(),
                              "error": "KernelBuildError: building shade_pixels.cl"}]}
    tn = "\n".join(report.tuning_section({"tuning": record}))
    assert "KernelBuildError: building shade_pixels.cl" in tn
    assert "No candidate could be timed" in tn and "Fastest" not in tn and "(chosen)" not in tn


def test_tuning_compares_each_candidate_with_the_default_round_by_round():
    """Where the host slows between rounds, the medians of two candidates'
    own times can rank them the wrong way round: here the candidate's median
    is half the default's, but it was slower in 5 rounds of 7.  The per-round
    ratio says so; a candidate faster in every round is clearly faster."""
    ms = 1e-3
    default = [20 * ms] * 4 + [10 * ms] * 3          # slow rounds first, then fast ones
    slower = [21 * ms, 21 * ms, 9 * ms, 9 * ms, 10.5 * ms, 10.5 * ms, 10.5 * ms]
    faster = [0.9 * t for t in default]
    got = tuning.compare_to_default({"library default": default, "slower": slower, "faster": faster})
    assert np.median(slower) / np.median(default) < 0.6                    # what the medians said
    assert got["slower"]["vs_default"] == pytest.approx(1.05)
    assert got["slower"]["faster_rounds"] == 2 and got["slower"]["rounds"] == 7
    assert not got["slower"]["clearly_faster"]
    assert got["faster"]["vs_default"] == pytest.approx(0.9) and got["faster"]["faster_rounds"] == 7
    assert got["faster"]["clearly_faster"]
    assert got["library default"]["vs_default"] == 1.0 and not got["library default"]["clearly_faster"]
    assert tuning.compare_to_default({"faster": faster}) == {}               # no default timed


def test_the_tuning_table_says_when_the_fastest_is_within_the_noise():
    record = _tuning(25, 24)
    for row, (k, n) in zip(record["candidates"], ((0, 7), (4, 7))):
        row.update(faster_rounds=k, rounds=n)
    noisy = {**record, "choice_clearly_faster": False, "choice_faster_rounds": [4, 7]}
    tn = "\n".join(report.tuning_section({"tuning": noisy}))
    assert "No candidate was clearly faster than the library default" in tn and "faster in 4 of 7 rounds" in tn
    assert "Fastest:" not in tn and "| 4 of 7 |" in tn
    cell = report.DEVICES_HEADER.index("tuning (8 lights)")
    pocl = _results("pocl-cpu", "PoCL CPU", 0.020, Target(portable=False).as_dict())
    intel = _results("intel-r-cpu", "Intel CPU", 0.025, Target(points_per_item=16).as_dict(), noisy)
    assert report.device_rows([pocl, intel])[1][cell].startswith("none clearly faster (best: 8 points per work-item")
    clear = {**record, "choice_clearly_faster": True, "choice_faster_rounds": [7, 7]}
    tn = "\n".join(report.tuning_section({"tuning": clear}))
    assert "Fastest: 8 points per work-item (0.96× of the default's time, faster in 7 of 7 rounds)" in tn


def test_tuning_times_every_candidate_on_one_relit_gbuffer(renderer):
    """Every candidate, the library default first, is timed on the shade_pixels
    launch of the same relit G-buffer and keeps the default's frame (a fresh
    frame lights through shade_barycentrics, which the replay does not keep)."""
    record = tuning.tune(renderer.device, quick=True)
    rows = {row["name"]: row for row in record["candidates"]}
    assert list(rows)[0] == "library default"
    for name, row in rows.items():
        assert "error" not in row, (name, row.get("error"))
        assert row["median_s"] > 0 and row["keeps_the_frame"], name
    assert rows["library default"]["vs_default"] == 1.0
    assert record["choice"] in rows
    assert all(row["rounds"] == record["rounds"] for row in rows.values())        # compared round by round
    assert record["choice_faster_rounds"] == [rows[record["choice"]]["faster_rounds"], record["rounds"]]


def test_run_to_run_asks_whether_the_last_run_lies_within_the_interval_the_earlier_runs_state(tmp_path):
    headlines = pytest.importorskip("bench.headlines")
    assert headlines.reproduced([1.0, 2.0, 1.5]) is None             # two earlier runs state no interval
    assert headlines.reproduced([1.0, 1.02, 0.98, 1.2]) is True
    assert headlines.reproduced([1.0, 1.02, 0.98, 1.3]) is False
    assert headlines.reproduced([1.0, 1.02, 0.98, 0.75]) is False    # below it as well as above
    kernels = (0.020, 0.0202, 0.0198, 0.030)                         # the last run is far slower than any before
    for k, seconds in enumerate(kernels, 1):
        folder = tmp_path / "runs" / str(k) / "results"
        folder.mkdir(parents=True)
        data = _results("pocl-cpu", "PoCL CPU", seconds, Target().as_dict())
        (folder / "pocl-cpu.json").write_text(__import__("json").dumps(data))
    md = "\n".join(report.run_to_run_section(tmp_path))
    row = next(line for line in md.splitlines() if line.startswith("| kernel throughput, 8 lights"))
    assert row.rstrip().endswith("**no** |")
    assert "The last run reproduces 0 of 1 headlines" in md


def test_t_quantiles_leave_one_percent_in_the_two_tails():
    """The table of t quantiles against the t density itself, integrated
    (Simpson's rule) over [-q, q]: 0.99 for every tabulated df."""
    headlines = pytest.importorskip("bench.headlines")

    def density(x, df):
        return math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2)) \
            * (1 + x * x / df) ** (-(df + 1) / 2)
    for df, q in enumerate(headlines.T_QUANTILE_99, 1):
        x = np.linspace(-q, q, 20001)
        y = density(x, df)
        h = x[1] - x[0]
        central = h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())
        assert abs(central - 0.99) < 2e-5, (df, q, central)


@pytest.mark.parametrize("n_runs", [3, 4, 6])
def test_prediction_interval_holds_one_more_run_as_often_as_it_states(n_runs):
    """Log-normal run values (a machine that slows whole runs by a factor):
    one more run falls within the interval of the runs before it in 99% of
    trials, whatever their scale and spread."""
    headlines = pytest.importorskip("bench.headlines")
    rng = np.random.default_rng(20)
    trials = 20000
    draws = 37.0 * np.exp(0.15 * rng.standard_normal((trials, n_runs + 1)))
    inside = sum(headlines.reproduced(list(row)) for row in draws)
    # binomial standard deviation at p = 0.99: 0.0007
    assert abs(inside / trials - headlines.PREDICTION_LEVEL) < 0.003
    assert headlines.prediction_interval([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert headlines.prediction_interval([2.0, -1.0, 3.0]) is None    # not a positive quantity


def test_consistency_without_a_stages_suite_has_nothing_to_compare():
    """A run of some suites only (python -m bench --suite endtoend): the
    Blinn pair needs the stages suite, so only pairs within endtoend remain."""
    headlines = pytest.importorskip("bench.headlines")
    frame = {"n": 3, "median": 0.050, "iqr": 0.002, "min": 0.049, "max": 0.052, "samples": [0.049, 0.050, 0.052]}
    slower = dict(frame, median=0.060)
    data = {"suites": {"endtoend": {"size": [64, 32], "rows": [
        {"mesh": "sphere", "triangles": 8, "clshade_phong": frame, "vtk": {"clshade": slower},
         "moderngl_rows": [{"lights": 1, "clshade": frame}]}]}}}
    pairs = headlines.consistency(data)
    assert [label for label, *_ in pairs] == ["Phong (reflect) frame, 64x32, 8-triangle sphere"]
    assert pairs[0][3] == pytest.approx(0.2) and pairs[0][4] is False


def test_results_files_are_written_whole_and_never_through_a_link(tmp_path):
    """The bench's results file replaces the old one in one step (clshade.atomicio):
    no temporary file is left beside it, and a symbolic link in its place is refused,
    its target untouched."""
    run = pytest.importorskip("bench.run")
    from clshade.errors import ValidationError
    path = tmp_path / "pocl-cpu.json"
    path.write_text("{}")
    run._write_results(path, {"slug": "pocl-cpu", "value": 1.5})
    assert __import__("json").loads(path.read_text()) == {"slug": "pocl-cpu", "value": 1.5}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pocl-cpu.json"]
    elsewhere = tmp_path / "elsewhere.json"
    elsewhere.write_text("kept")
    link = tmp_path / "linked.json"
    link.symlink_to(elsewhere)
    with pytest.raises(ValidationError, match="symbolic link"):
        run._write_results(link, {"slug": "x"})
    assert elsewhere.read_text() == "kept"


def test_paired_ratios_are_each_rounds_own():
    """paired_ratios divides each round's numerator by the same round's
    denominator: its median, IQR, the rounds and those below 1; lists that
    do not pair are refused."""
    common = pytest.importorskip("bench.common")
    got = common.paired_ratios([4.0, 3.0, 10.0, 2.0], [2.0, 2.0, 4.0, 4.0])
    assert got["samples"] == [2.0, 1.5, 2.5, 0.5]
    assert got["median"] == pytest.approx(1.75) and got["iqr"] == pytest.approx(2.125 - 1.25)
    assert got["rounds"] == 4 and got["below_one"] == 1
    with pytest.raises(ValueError, match="3 numerators for 2 denominators"):
        common.paired_ratios([1, 2, 3], [1, 2])


def test_specialise_speedups_are_the_rounds_ratios_and_the_report_gives_both():
    """The specialise suite's speed-ups are the median of the rounds' ratios
    (uber ÷ specialised in the same round), not the ratio of the medians,
    which the record and the report keep beside it."""
    specialize = pytest.importorskip("bench.suites.specialize")
    ms = 1e-3
    uber = [16.1, 16.2, 16.4, 11.1, 14.7, 11.2, 10.7, 10.7, 15.4, 11.3]
    spec = [10.8, 10.4, 10.7, 10.8, 10.3, 8.0, 8.3, 8.0, 11.0, 10.8]
    out = {}
    for key, values in (("uber", uber), ("specialized", spec)):
        sp = {"samples": [v * ms for v in values], "median": float(np.median(values)) * ms}
        for part in ("frame", "relight", "kernel"):
            out[f"{key}_{part}"] = sp
            out[f"{key}_{part}_s"] = sp["median"]
    specialize._speedups(out, "uber", "specialized")
    rounds = np.median(np.asarray(uber) / np.asarray(spec))
    assert out["frame_speedup"] == pytest.approx(rounds) and rounds > 1.3
    of_medians = np.median(uber) / np.median(spec)
    assert out["frame_speedup_of_medians"] == pytest.approx(of_medians) and of_medians < 1.3
    row = {"scene": "1 point, diffuse only (test)", **out}
    targets = report.targets({"suites": {"specialize": {"rows": [row], "light_rows": []}}})
    line = next(t for t in targets if t[0].startswith("issue 5, 12 (3)"))
    assert line[1].startswith(f"{rounds:.2f}×") and "of medians 1.23×" in line[1] and line[3] is True


@pytest.mark.parametrize("record, line", [
    ({"choice": "plain image stores", "default_is_choice": False, "choice_clearly_faster": False},
     "none clearly faster than the library default (best: plain image stores)"),
    ({"choice": "work-group 64", "default_is_choice": False, "choice_clearly_faster": True},
     "work-group 64 clearly faster than the library default"),
    ({"choice": "library default", "default_is_choice": True, "choice_clearly_faster": False},
     "the library default fastest"),
    ({"choice": None}, "no candidate timed"),
    ({"error": "RuntimeError: no device"}, "failed: RuntimeError: no device"),
])
def test_the_tuning_line_says_whether_the_fastest_is_clearly_faster(record, line):
    """The bench's progress line after the tuning names a candidate as faster
    only where it was clearly faster, as the report's tuning table does."""
    assert tuning.outcome(record) == line
