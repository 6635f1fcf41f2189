"""The per-device choices, measured: before the suites of a device run, the
8-light per-pixel kernel of the throughput suite's scene is timed with the
library's default target for that device (clshade.Target.for_device) and
with a few alternatives, each one field away from it: the other points per
work-item (1, 8, 16), the other float power (polynomial or powr), the other
kernel path (portable or PoCL 3.0), streaming or plain stores of the colour
image and a fixed work-group size.

Every candidate renders the same G-buffer (one rasterization, shared), its
frame is checked against the default's (within the float contract, 1e-5),
and its lighting kernel is re-enqueued on that frame's own buffers: one
launch per candidate per round, the candidates in turns (the order rotating
each round), so that load from elsewhere hits them alike.  The time is the
launch's device time (OpenCL profiling event); the record keeps each
candidate's spread (bench.common.spread) and the fastest candidate that
keeps the frame.

A candidate is compared with the default round by round: its time over
the default's in the same round (the two launches were made moments
apart), then the median of those ratios (compare_to_default).  The
medians of the two candidates' own times are not compared: where the
host's speed changes between rounds they can differ by more than the
candidates do (a 15-round run once put streaming stores at 0.84x of
Intel's default by medians, while the per-round ratios had a median of
1.02 and the candidate was faster in 5 rounds of 15).  The fastest is
called clearly faster only where it beat the default in at least three
rounds of four (CLEARLY_FASTER_SHARE).

The suites still run with the library default, the target a user gets from
a plain ``clshade.Renderer(device)``: the tuning table shows whether that
default is the measured best on this machine, and by how much the
alternatives differ.  It does not change what is measured elsewhere."""
from __future__ import annotations

import math

import numpy as np

import clshade
from clshade.target import Target

from . import common
from .progress import bar as progress_bar

LIGHTS = 8
#: Frames within this of the default's keep the maths (the float contract).
MAX_ABS_DIFF = 1e-5
#: A candidate is clearly faster than the default where it was faster in at
#: least this share of the rounds (15 rounds: 12).
CLEARLY_FASTER_SHARE = 0.75


class _Replay(clshade.Renderer):
    """A Renderer that keeps the last lighting launch of a render (kernel,
    size, arguments) so that it can be enqueued again on the same buffers.
    Renderer.enqueue is the one place a frame's kernels are enqueued (the
    hook bench.common.KernelTimer uses too)."""

    def __init__(self, device, target):
        super().__init__(device, target=target)
        self.launch = None

    def enqueue(self, kernel, n, args, events=None):     # noqa: D401 - hook
        event = super().enqueue(kernel, n, args, events)
        if kernel.function_name == "shade_pixels":
            self.launch = (kernel, n, args)
        return event

    def once(self) -> float:
        """Device seconds of one more launch of the kept lighting kernel."""
        kernel, n, args = self.launch
        events = []
        super().enqueue(kernel, n, args, events)
        self.queue.finish()
        return common.event_seconds(events[0])


def candidates(default: Target) -> dict:
    """{name: changes} of the targets measured: the default and each
    alternative one field away from it."""
    out = {"library default": {}}
    for width in (1, 8, 16):
        if width != default.points_per_item:
            out[f"{width} point{'s' if width > 1 else ''} per work-item"] = {"points_per_item": width}
    out["powr" if default.pow == "poly" else "polynomial pow"] = {"pow": "powr" if default.pow == "poly" else "poly"}
    out["PoCL 3.0 path" if default.portable else "portable path"] = {"portable": not default.portable}
    out["plain image stores" if default.stream_stores else "streaming image stores"] = {
        "stream_stores": not default.stream_stores}
    out["work-group 64" if default.work_group is None else "runtime's work-group"] = {
        "work_group": 64 if default.work_group is None else None}
    return out


def timed_in_turns(launches: dict, rounds: int, after_round=lambda k: None) -> dict:
    """{name: [seconds, one per round]}: each round calls every launch once
    (a callable returning its seconds), the order rotating by one each round
    so that no candidate always goes first.  No launches (every candidate
    failed to build): {} after the same number of after_round calls."""
    names = list(launches)
    times = {name: [] for name in names}
    for k in range(rounds):
        turn = k % len(names) if names else 0
        for name in names[turn:] + names[:turn]:
            times[name].append(launches[name]())
        after_round(k)
    return times


def compare_to_default(times: dict, default: str = "library default") -> dict:
    """{name: comparison} for every candidate of times ({name: [seconds, one
    per round]}, as timed_in_turns gives them) against the default's times:
    ratios, the spread (bench.common.spread) of its time over the default's
    in each round; vs_default, their median; faster_rounds of rounds, the
    rounds it was faster in; clearly_faster, whether those are at least
    CLEARLY_FASTER_SHARE of the rounds.  {} where the default was not timed."""
    if default not in times:
        return {}
    out = {}
    for name, values in times.items():
        paired = common.paired_ratios(values, times[default])
        ratios = {k: v for k, v in paired.items() if k not in ("rounds", "below_one")}
        faster, rounds = paired["below_one"], paired["rounds"]
        out[name] = {"ratios": ratios, "vs_default": ratios["median"], "faster_rounds": faster, "rounds": rounds,
                     "clearly_faster": name != default and faster >= math.ceil(CLEARLY_FASTER_SHARE * rounds)}
    return out


def outcome(record: dict) -> str:
    """One line for a tuning record: its error, or the candidate that was
    clearly faster than the library default, or that none was (with the
    best of them), as the report's tuning table says it."""
    if record.get("error"):
        return f"failed: {record['error']}"
    choice = record.get("choice")
    if choice is None:
        return "no candidate timed"
    if record.get("default_is_choice"):
        return "the library default fastest"
    if record.get("choice_clearly_faster", True):
        return f"{choice} clearly faster than the library default"
    return f"none clearly faster than the library default (best: {choice})"


def choose(rows: list, times: dict) -> dict:
    """The fastest eligible candidate: each timed row of rows (name,
    median_s, target, keeps_the_frame) gets its compare_to_default fields
    from times ({name: [seconds per round]}); returns the record's choice
    fields.  The fastest by its per-round ratio to the default (by its
    median time where the default was not timed)."""
    paired = compare_to_default(times)
    for row in rows:
        if row["name"] in paired:
            row.update(paired[row["name"]])
    eligible = [r for r in rows if "median_s" in r and r.get("keeps_the_frame", True)]
    best = min(eligible, key=lambda r: (r.get("vs_default", np.inf), r["median_s"])) if eligible else None
    return {"choice": best["name"] if best else None,
            "choice_target": best["target"] if best else None,
            "default_is_choice": bool(best and best["name"] == "library default"),
            "choice_vs_default": best.get("vs_default") if best else None,
            # the fastest beat the default in 3 rounds of 4 (False: within the rounds' noise)
            "choice_clearly_faster": bool(best and best.get("clearly_faster")),
            "choice_faster_rounds": [best.get("faster_rounds"), best.get("rounds")] if best else None}


def tune(device, quick: bool = False) -> dict:
    """Measure the candidates on device; the record the results file keeps."""
    width, height = (480, 270) if quick else (960, 540)
    rounds = 7 if quick else 15
    scene = common.screen_filling_scene(LIGHTS)
    default = Target.for_device(device)
    cands = candidates(default)
    # candidates the device is known not to build (clshade.Target.build_problem) are recorded, not tried:
    # PoCL's compiler aborts the whole process on some of them
    problems = {name: default.replace(**changes).build_problem(device) for name, changes in cands.items()}
    not_buildable = [{"name": name, "changes": cands[name], "reason": why} for name, why in problems.items() if why]
    cands = {name: changes for name, changes in cands.items() if not problems[name]}
    bar = progress_bar(len(cands) + rounds, "tuning")
    rows, renderers, frames = [], {}, {}
    gbuffer = None                         # one rasterization for every candidate: later ones relight it
    for name, changes in cands.items():
        target = default.replace(**changes)
        row = {"name": name, "changes": changes, "target": target.as_dict(), "describe": target.describe()}
        try:
            r = _Replay(device, target)
            if gbuffer is None:
                # a fresh frame interpolates on the device (shade_barycentrics):
                # its G-buffer, relit, is what every candidate's shade_pixels lights
                gbuffer = r.render(scene, width, height, shading="phong").gbuffer
            frame = r.render(scene, width, height, shading="phong", gbuffer=gbuffer)
            if r.launch is None:
                raise RuntimeError("no shade_pixels launch in the frame")
            r.once()                    # warm-up launch, not counted
            renderers[name], frames[name] = r, frame.color
        except Exception as exc:         # a path this device cannot build loses its own row only
            row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        rows.append(row)
        bar.advance(name)
    times = timed_in_turns({name: r.once for name, r in renderers.items()}, rounds,
                           lambda k: bar.advance(f"round {k + 1}"))
    bar.close()
    base = frames.get("library default")
    for row in rows:
        name = row["name"]
        if name not in times:
            continue
        row["spread"] = common.spread(times[name])
        row["median_s"] = row["spread"]["median"]
        if base is not None:
            row["max_abs_diff_vs_default"] = float(np.max(np.abs(frames[name].astype(np.float64) - base)))
            row["keeps_the_frame"] = row["max_abs_diff_vs_default"] <= MAX_ABS_DIFF
    return {
        "scene": f"the throughput suite's scene: UV sphere 256x128 covering every pixel, {LIGHTS} point lights "
                 "with attenuation, Blinn-Phong, float",
        "size": [width, height], "lights": LIGHTS, "rounds": rounds,
        "timing": "device time of one shade_pixels launch (profiling event) on the frame's own buffers; "
                  "candidates in turns, the order rotating each round; one warm-up launch each; 'vs default': "
                  "the median over the rounds of the candidate's time over the default's in the same round",
        "max_abs_diff_allowed": MAX_ABS_DIFF,
        "library_default": default.as_dict(),
        "candidates": rows,
        "not_buildable": not_buildable,
        **choose(rows, times),
        "note": "The suites run with the library default (what clshade.Renderer(device) gives); "
                "'choice' is the fastest candidate on this machine in this run",
    }
