"""Command line: ``clshade render | compare | view | devices | bench | demo``.

Scenes come from TOML scene files (see :mod:`clshade.scenefile`).  Exit code
0 on success; bad input prints one line, ``clshade: error: ...``, on stderr
and exits with 2 (1 when something fails after the input was accepted).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from .errors import DeviceError, ValidationError
from .frame import TIMINGS as STAGES
from .settings import PRECISIONS, RASTERIZERS, SHADINGS, SPECULAR_MODELS

EPILOG = """examples:
  clshade render scenes/demo.toml -o out/phong.png --shading phong --size 1920x1080
  clshade compare scenes/demo.toml -o out/compare
  clshade view scenes/demo.toml
  clshade devices
Scene files are TOML; see README.md or `python -c "import clshade.scenefile as s; help(s)"`.
Choose the OpenCL device with --device NAME or CLSHADE_DEVICE=NAME (a substring of a
platform or device name, as `clshade devices` lists them)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1920x1080, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"expected width and height in [1, 16384], got {text!r}")
    return w, h


def _console(stderr: bool = False):
    from rich.console import Console
    return Console(stderr=stderr, highlight=False, soft_wrap=False)


def _timings_table(rows: dict, title: str):
    from rich.table import Table
    table = Table(title=f"{title}, milliseconds", title_justify="left")
    table.add_column("mode")
    for stage in STAGES:
        table.add_column(stage, justify="right")
    for name, timings in rows.items():
        table.add_row(name, *(f"{timings.get(s, float('nan')) * 1e3:.2f}" for s in STAGES))
    return table


def _load(args):
    from . import scenefile
    return scenefile.load(args.scene)


def _settings(sf, args) -> dict:
    """Render settings: the scene file's, overridden by the command line."""
    kwargs = sf.render_kwargs()
    for key in ("shading", "specular", "precision", "rasterizer"):
        value = getattr(args, key, None)
        if value is not None:
            kwargs[key] = value
    return kwargs


def _size_of(sf, args) -> tuple[int, int]:
    return args.size if args.size is not None else (sf.width, sf.height)


def _renderer(args):
    from .render import Renderer
    return Renderer(args.device)


def _render(args) -> int:
    from .programs import build_options
    sf = _load(args)
    width, height = _size_of(sf, args)
    kwargs = _settings(sf, args)
    renderer = _renderer(args)
    frame = renderer.render(sf.scene, width, height, **kwargs)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    frame.save(out)
    console = _console()
    console.print(f"wrote {out} ({width}x{height}, {frame.shading}) in {frame.timings['total'] * 1e3:.1f} ms")
    if args.explain:
        from rich.table import Table
        scene = sf.scene
        kinds = {"point": 0, "directional": 0, "spot": 0}
        for light in scene.lights:
            kinds[light.kind] += 1
        table = Table(title="how this frame was made", title_justify="left", show_header=False)
        table.add_column("what")
        table.add_column("value")
        table.add_row("scene", f"{args.scene}: {len(scene.objects)} objects, "
                               f"{sum(o.mesh.n_faces for o in scene.objects)} triangles, "
                               f"{sum(o.mesh.n_vertices for o in scene.objects)} vertices")
        table.add_row("lights", ", ".join(f"{n} {k}" for k, n in kinds.items()) or "none")
        table.add_row("camera", f"{scene.camera.projection}, eye {scene.camera.eye}, at {scene.camera.at}")
        table.add_row("shading", f"{frame.shading} (specular {frame.specular}, precision {frame.precision}, "
                                 f"rasterizer {frame.rasterizer})")
        where = {"flat": "lighting once per face (Newell normal at the centroid)",
                 "gouraud": "lighting once per vertex, colours interpolated per pixel",
                 "phong": "lighting once per covered pixel on the interpolated normal",
                 "toon": "lighting per covered pixel with L.N quantised to bands"}[frame.shading]
        table.add_row("where", where)
        plan = frame.plan
        options = build_options(frame.precision, frame.specular, frame.shading == "toon", plan.defines)
        table.add_row("build options", " ".join(options) or "(none)")
        table.add_row("plan", plan.explain())
        covered = int((frame.gbuffer.face_id >= 0).sum())
        table.add_row("pixels", f"{covered} of {width * height} covered")
        table.add_row("device", frame.device)
        console.print(table)
        console.print(_timings_table({frame.shading: frame.timings}, "timings of this first render (with build)"))
    return 0


def _save_error_map(diff, path: Path) -> None:
    """The error map as a colour-mapped PNG (inferno, 0 .. its maximum)."""
    import numpy as np
    from PIL import Image
    peak = float(diff.max())
    scaled = np.clip(diff / (peak if peak > 0 else 1.0), 0.0, 1.0)
    try:
        from matplotlib import colormaps
        rgb = colormaps["inferno"](scaled)[..., :3]
    except Exception:  # pragma: no cover - matplotlib comes with pyvista
        rgb = np.repeat(scaled[..., None], 3, axis=-1)
    Image.fromarray(np.floor(rgb * 255 + 0.5).astype(np.uint8), mode="RGB").save(str(path))


def _compare(args) -> int:
    from . import view
    sf = _load(args)
    width, height = _size_of(sf, args)
    kwargs = _settings(sf, args)
    kwargs.pop("shading")
    renderer = _renderer(args)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    frames, rows = {}, {}
    for shading in SHADINGS:
        first = renderer.render(sf.scene, width, height, shading=shading, **kwargs)
        frame = renderer.render(sf.scene, width, height, shading=shading, **kwargs)
        frame.save(out / f"{shading}.png")
        frames[shading] = frame
        rows[shading] = dict(frame.timings, build=first.timings["build"])
    diff = view.error_map(frames["gouraud"], frames["phong"])
    _save_error_map(diff, out / "gouraud_minus_phong.png")
    summary = {"scene": str(args.scene), "size": [width, height], "device": frames["phong"].device,
               "settings": {k: (v if isinstance(v, (bool, str)) else list(v)) for k, v in kwargs.items()},
               "timings_s": rows,
               "gouraud_minus_phong": {"max": float(diff.max()), "mean": float(diff.mean())}}
    (out / "timings.json").write_text(json.dumps(summary, indent=2) + "\n")
    console = _console()
    device = renderer.device.name.strip()
    console.print(_timings_table(rows, f"{width}x{height} on {device}: second render of each mode "
                                       "(build: the first)"))
    console.print(f"gouraud vs phong: max |difference| {float(diff.max()):.4f}, mean {float(diff.mean()):.5f}")
    written = [f"{s}.png" for s in SHADINGS] + ["gouraud_minus_phong.png", "timings.json"]
    if not args.no_montage:
        panels = list(frames.values()) + [diff]
        titles = list(SHADINGS) + ["error: gouraud - phong"]
        try:
            view.compare(panels, titles, screenshot=out / "compare.png")
        except Exception as exc:   # no OpenGL for pyvista: the other files are written already
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            print(f"clshade: error: could not draw compare.png with pyvista ({first}); "
                  f"the other images are in {out}/; use --no-montage to skip it", file=sys.stderr)
            return 1
        written.append("compare.png")
    console.print(f"wrote {', '.join(written)} to {out}/")
    return 0


def _view(args) -> int:
    from . import view
    sf = _load(args)
    kwargs = _settings(sf, args)
    width, height = _size_of(sf, args)
    renderer = _renderer(args)
    off_screen = True if args.screenshot else None
    if args.screenshot:
        Path(args.screenshot).parent.mkdir(parents=True, exist_ok=True)
    viewer = view.Viewer(sf.scene, renderer, window_size=(width, height), off_screen=off_screen, **kwargs)
    viewer.show(screenshot=args.screenshot)
    if args.screenshot:
        _console().print(f"wrote {args.screenshot} ({width}x{height}, {viewer.options['shading']}, "
                         f"{viewer.frames} clshade frame{'s' if viewer.frames != 1 else ''})")
    return 0


def _devices(_args) -> int:
    from rich.table import Table
    from .device import all_devices, find_device
    import pyopencl as cl
    default = find_device()
    table = Table(title="OpenCL devices (* = default)", title_justify="left")
    for col in ("", "device", "type", "platform", "version", "units", "memory", "fp64"):
        table.add_column(col)
    for d in all_devices():
        table.add_row("*" if d == default else "", d.name.strip(), cl.device_type.to_string(d.type),
                      d.platform.name.strip(), d.platform.version.strip(), str(d.max_compute_units),
                      f"{d.global_mem_size // 2**20} MiB", "yes" if d.double_fp_config else "no")
    console = _console()
    console.print(table)
    console.print("Choose another with --device NAME or CLSHADE_DEVICE=NAME (a substring of the "
                  "device or platform name), or with pyopencl's PYOPENCL_CTX.")
    return 0


def _bench_root() -> Path | None:
    """The folder holding bench/ (the source checkout): the working directory or the package's parent."""
    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        bench = root / "bench"
        if (bench / "__main__.py").is_file() or (bench / "run.py").is_file():
            return root
    return None


def _bench(args) -> int:
    root = _bench_root()
    if root is None:
        print("clshade: error: the benchmark is not available: no bench/run.py here or beside the "
              "clshade package (it ships with the source tree; run `clshade bench` from a checkout)",
              file=sys.stderr)
        return 2
    module = "bench" if (root / "bench" / "__main__.py").is_file() else "bench.run"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH")) if p)
    rest = [a for a in args.rest if a != "--"] if args.rest[:1] == ["--"] else args.rest
    return subprocess.call([sys.executable, "-m", module, *rest], cwd=str(root), env=env)


def _demo(args) -> int:
    from .demo import main as demo_main
    return demo_main(args.rest)


def _add_scene_options(p, *, shading: bool = True, output: str | None = None) -> None:
    p.add_argument("scene", metavar="SCENE.toml", help="the scene file (TOML)")
    if output == "file":
        p.add_argument("-o", "--output", required=True, metavar="OUT.png", help="the PNG to write")
    elif output == "dir":
        p.add_argument("-o", "--output", required=True, metavar="DIR", help="the folder to write to")
    if shading:
        p.add_argument("--shading", choices=SHADINGS, help="shading mode (default: the scene file's, else phong)")
    p.add_argument("--specular", choices=SPECULAR_MODELS, help="specular model (default: the scene file's)")
    p.add_argument("--precision", choices=PRECISIONS,
                   help="kernel precision (default: the scene file's, else float)")
    p.add_argument("--rasterizer", choices=RASTERIZERS,
                   help="host rasterizer of the G-buffer (default: the renderer's)")
    p.add_argument("--size", type=_size, metavar="WxH", help="image size, e.g. 1920x1080 (default: the scene file's)")
    p.add_argument("--device", metavar="NAME", help="OpenCL device or platform name substring "
                                                    "(default: CLSHADE_DEVICE, else PoCL's CPU device)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    parser = _Parser(prog="clshade", description="Deferred shading of triangle meshes on OpenCL.",
                     epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"clshade {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("render", help="render a scene file to a PNG",
                       description="Render SCENE.toml to a PNG with one shading mode.")
    _add_scene_options(p, output="file")
    p.add_argument("--explain", action="store_true",
                   help="print how the frame was made: scene, lights, kernel options, device, timings")
    p.set_defaults(func=_render)

    p = sub.add_parser("compare", help="render all four modes, the Gouraud-Phong error map and timings",
                       description="Render SCENE.toml flat, gouraud, phong and toon; write each PNG, "
                                   "gouraud_minus_phong.png, timings.json and compare.png (side by side) "
                                   "to DIR and print a timings table.")
    _add_scene_options(p, shading=False, output="dir")
    p.add_argument("--no-montage", action="store_true", help="skip compare.png (needs OpenGL for pyvista)")
    p.set_defaults(func=_compare)

    p = sub.add_parser("view", help="interactive viewer: the camera re-renders through clshade",
                       description="Open a pyvista window on SCENE.toml; moving the camera re-renders "
                                   "the frame through clshade (per-pixel Phong unless --shading).")
    _add_scene_options(p)
    p.add_argument("--screenshot", metavar="OUT.png", help="render off-screen to this PNG instead of opening a window")
    p.set_defaults(func=_view)

    p = sub.add_parser("devices", help="list OpenCL devices", description="List OpenCL devices.")
    p.set_defaults(func=_devices)

    p = sub.add_parser("bench", help="run the benchmark (bench/ in the source tree)",
                       description="Run the benchmark of the source tree (python -m bench, or "
                                   "python -m bench.run); further arguments go to it "
                                   "(`clshade bench -- --help` for its own help).")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments for the benchmark")
    p.set_defaults(func=_bench)

    # animate and sweep: many frames through clshade.batch (clshade/cli_batch.py)
    from .cli_batch import add_parsers as add_batch_parsers
    add_batch_parsers(sub, _add_scene_options)

    p = sub.add_parser("demo", help="render the demo scene in all modes (see python -m clshade.demo -h)")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_demo)
    return parser


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["bench"], ["demo"]) and argv[1:2] not in (["-h"], ["--help"]):
        # everything after the command belongs to the benchmark or the demo, options included
        args = argparse.Namespace(rest=argv[1:], func=_bench if argv[0] == "bench" else _demo)
    else:
        args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValidationError, DeviceError, OSError, ImportError) as exc:
        print(f"clshade: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("clshade: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
