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
    sf = scenefile.load(args.scene)
    if getattr(args, "shadows", False):          # --shadows: every light casts shadows
        import dataclasses
        scene = sf.scene
        lights = tuple(dataclasses.replace(light, shadows=True) for light in scene.lights)
        sf = dataclasses.replace(sf, scene=dataclasses.replace(scene, lights=lights))
    if getattr(args, "fit", False):
        sf = _fitted(sf, args)
    return sf


def _fitted(sf, args):
    """The scene file with its camera replaced by Camera.fit along the file's
    own view direction, up, field of view and projection (--fit)."""
    import dataclasses
    import numpy as np
    from .scene import Camera
    cam = sf.scene.camera
    width, height = _size_of(sf, args)
    fitted = Camera.fit(sf.scene, direction=tuple(np.subtract(cam.at, cam.eye)), up=cam.up, fov_y=cam.fov_y,
                        aspect=width / height, projection=cam.projection)
    return dataclasses.replace(sf, scene=dataclasses.replace(sf.scene, camera=fitted))


def _toon_bands(text: str) -> tuple:
    """--toon-bands: comma-separated band lower edges in [0, 1]."""
    try:
        edges = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers such as 0.25,0.5,0.75, got {text!r}") \
            from None
    from .packing import toon_bands
    try:
        toon_bands(edges)
    except ValidationError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return edges


def _settings(sf, args) -> dict:
    """Render settings: the scene file's, overridden by the command line."""
    kwargs = sf.render_kwargs()
    for key in ("shading", "specular", "precision", "rasterizer", "shadow_map", "shadow_filter", "samples"):
        value = getattr(args, key, None)
        if value is not None:
            kwargs[key] = value
    width = getattr(args, "outline", None)
    if width is not None:          # --outline [WIDTH]: on, over the scene file's outline table if any
        table = kwargs.get("outline")
        kwargs["outline"] = dict(table if isinstance(table, dict) else {}, width=width)
    if getattr(args, "toon_bands", None) is not None:
        kwargs["toon"] = args.toon_bands
    return kwargs


def _picture(args) -> dict:
    """Frame.save's encoding arguments from the command line, checked."""
    from . import imageio_formats as fmt
    return {"encoding": fmt.check_encoding(getattr(args, "encoding", None)),
            "exposure": fmt.check_exposure(getattr(args, "exposure", 0.0))}


def _size_of(sf, args) -> tuple[int, int]:
    return args.size if args.size is not None else (sf.width, sf.height)


def _renderer(args):
    from .render import Renderer
    return Renderer(args.device)


def _render(args) -> int:
    from . import imageio_formats
    from .programs import build_options
    out = _output_file(args.output)
    imageio_formats.format_of(args.output, args.bits, "-o")     # a bad extension is refused before rendering
    picture = _picture(args)
    sf = _load(args)
    width, height = _size_of(sf, args)
    kwargs = _settings(sf, args)
    renderer = _renderer(args)
    frame = renderer.render(sf.scene, width, height, **kwargs)
    out.parent.mkdir(parents=True, exist_ok=True)
    frame.save(out, bits=args.bits, **picture)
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


def _output_file(text: str, name: str = "-o", png_only: bool = False) -> Path:
    """-o of render (an image file name; its format was checked by
    clshade.imageio_formats.format_of) or --screenshot of view (name; a .png,
    png_only): no directory and no link (checked before anything is rendered)."""
    from .atomicio import check_target
    kind = "an output file name ending in .png" if png_only else "an output file name"
    if text in ("", "-"):
        raise ValidationError(f"{name}: expected {kind}, got {text!r}")
    out = Path(text)
    if png_only and out.suffix.lower() != ".png":
        raise ValidationError(f"{name}: expected {kind}, got {text!r}")
    if out.parent.is_dir():
        check_target(out, name)
    elif out.parent.exists():
        raise ValidationError(f"{name}: {str(out.parent)!r} is not a folder")
    if out.is_symlink() or out.is_dir():
        check_target(out, name)
    return out


#: What compare writes into its folder.
_COMPARE_FILES = tuple(f"{s}.png" for s in SHADINGS) + ("gouraud_minus_phong.png", "timings.json", "compare.png")


def _save_error_map(diff, path: Path) -> None:
    """The error map as a colour-mapped PNG (inferno, 0 .. its maximum)."""
    import numpy as np
    from .atomicio import write_png
    peak = float(diff.max())
    scaled = np.clip(diff / (peak if peak > 0 else 1.0), 0.0, 1.0)
    try:
        from matplotlib import colormaps
        rgb = colormaps["inferno"](scaled)[..., :3]
    except Exception:  # pragma: no cover - matplotlib comes with pyvista
        rgb = np.repeat(scaled[..., None], 3, axis=-1)
    write_png(path, np.floor(rgb * 255 + 0.5).astype(np.uint8), "RGB")


def _compare(args) -> int:
    from . import view
    sf = _load(args)
    width, height = _size_of(sf, args)
    kwargs = _settings(sf, args)
    kwargs.pop("shading")
    from .atomicio import check_target, write_png, write_text
    picture = _picture(args)
    out = Path(args.output)
    if args.output in ("", "-") or (out.exists() and not out.is_dir()):
        raise ValidationError(f"-o: expected a folder to write to, got {args.output!r}")
    if out.is_symlink() and not out.exists():
        raise ValidationError(f"-o: {args.output!r} is a symbolic link to nothing; expected a folder to write to")
    if out.is_dir():
        for name in _COMPARE_FILES:     # a link or folder in the way: refused before anything is written
            check_target(out / name, f"-o: {name}")
    renderer = _renderer(args)
    out.mkdir(parents=True, exist_ok=True)
    frames, rows = {}, {}
    for shading in SHADINGS:
        first = renderer.render(sf.scene, width, height, shading=shading, **kwargs)
        frame = renderer.render(sf.scene, width, height, shading=shading, **kwargs)
        frame.save(out / f"{shading}.png", **picture)
        frames[shading] = frame
        rows[shading] = dict(frame.timings, build=first.timings["build"])
    diff = view.error_map(frames["gouraud"], frames["phong"])
    _save_error_map(diff, out / "gouraud_minus_phong.png")
    summary = {"scene": str(args.scene), "size": [width, height], "device": frames["phong"].device,
               "settings": {k: (v if isinstance(v, (bool, str, int)) else list(v)) for k, v in kwargs.items()},
               "timings_s": rows,
               "gouraud_minus_phong": {"max": float(diff.max()), "mean": float(diff.mean())}}
    write_text(out / "timings.json", json.dumps(summary, indent=2) + "\n")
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
            pixels = view.compare(panels, titles, off_screen=True)
        except Exception as exc:   # no OpenGL for pyvista: the other files are written already
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            print(f"clshade: error: could not draw compare.png with pyvista ({first}); "
                  f"the other images are in {out}/; use --no-montage to skip it", file=sys.stderr)
            return 1
        write_png(out / "compare.png", pixels, "RGB")
        written.append("compare.png")
    console.print(f"wrote {', '.join(written)} to {out}/")
    return 0


def _view(args) -> int:
    from . import view
    sf = _load(args)
    if not args.screenshot and not view.has_display():
        # VTK would draw off screen, show nothing and return: say so instead
        print("clshade: error: no display to open a window on (neither DISPLAY nor WAYLAND_DISPLAY is set); "
              "use --screenshot PATH to render off screen to an image", file=sys.stderr)
        return 2
    kwargs = _settings(sf, args)
    # the viewer renders with the default shadow-map size and filter (or the lights' own)
    kwargs.pop("shadow_map", None)
    kwargs.pop("shadow_filter", None)
    width, height = _size_of(sf, args)
    renderer = _renderer(args)
    off_screen = True if args.screenshot else None
    if args.screenshot:
        shot = _output_file(args.screenshot, "--screenshot", png_only=True)
        shot.parent.mkdir(parents=True, exist_ok=True)
    viewer = view.Viewer(sf.scene, renderer, window_size=(width, height), off_screen=off_screen, **kwargs)
    if args.screenshot:
        from .atomicio import replacing
        with replacing(shot, "--screenshot") as tmp:    # pyvista writes the PNG; whole or not at all
            viewer.show(screenshot=tmp)
    else:
        viewer.show()
    if args.screenshot:
        _console().print(f"wrote {args.screenshot} ({width}x{height}, {viewer.options['shading']}, "
                         f"{viewer.frames} clshade frame{'s' if viewer.frames != 1 else ''})")
    return 0


def _devices(_args) -> int:
    from rich.table import Table
    from .device import all_devices, find_device, kind
    from .target import Target
    default = find_device()
    table = Table(title="OpenCL devices (* = default)", title_justify="left")
    for col in ("", "device", "type", "platform", "version", "units", "memory", "fp64", "points/item, path"):
        table.add_column(col)
    for d in all_devices():
        t = Target.for_device(d)
        table.add_row("*" if d == default else "", d.name.strip(), kind(d),
                      d.platform.name.strip(), d.platform.version.strip(), str(d.max_compute_units),
                      f"{d.global_mem_size // 2**20} MiB", "yes" if t.fp64 else "no",
                      f"{t.points_per_item}, {'portable' if t.portable else 'PoCL 3.0'}")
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
        from .imageio_formats import formats_text
        p.add_argument("-o", "--output", required=True, metavar="OUT.png",
                       help=f"the image to write; its extension picks the format: {formats_text()}")
        p.add_argument("--bits", type=int, choices=(8, 16), default=8, help="bits per channel (16: .png only)")
    elif output == "dir":
        p.add_argument("-o", "--output", required=True, metavar="DIR", help="the folder to write to")
    if shading:
        p.add_argument("--shading", choices=SHADINGS, help="shading mode (default: the scene file's, else phong)")
    p.add_argument("--specular", choices=SPECULAR_MODELS, help="specular model (default: the scene file's)")
    p.add_argument("--precision", choices=PRECISIONS,
                   help="kernel precision (default: the scene file's, else float)")
    p.add_argument("--rasterizer", choices=RASTERIZERS,
                   help="host rasterizer of the G-buffer (default: the renderer's)")
    p.add_argument("--outline", type=int, nargs="?", const=1, metavar="WIDTH",
                   help="draw toon outlines (silhouettes and creases), WIDTH pixels wide (default 1); "
                        "the scene file's [render] outline table sets the rest")
    p.add_argument("--size", type=_size, metavar="WxH", help="image size, e.g. 1920x1080 (default: the scene file's)")
    p.add_argument("--shadows", action="store_true", help="every light casts shadows (shadow maps)")
    p.add_argument("--shadow-map", type=int, metavar="N", dest="shadow_map",
                   help="shadow-map texels per side, a power of two (default: 2048, or the light's own)")
    p.add_argument("--shadow-filter", choices=("none", "pcf3", "pcf5"), dest="shadow_filter",
                   help="shadow-map filter (default: pcf3, or the light's own)")
    p.add_argument("--device", metavar="NAME", help="OpenCL device or platform name substring "
                                                    "(default: CLSHADE_DEVICE, else PoCL's CPU device)")
    _add_picture_options(p, encoding=output is not None)


def _add_picture_options(p, *, encoding: bool) -> None:
    """Antialiasing, framing, toon bands and (for commands that write images)
    the colour encoding."""
    from .antialias import SAMPLE_COUNTS
    from .imageio_formats import DEFAULT_ENCODING, ENCODINGS
    p.add_argument("--samples", type=int, choices=SAMPLE_COUNTS,
                   help="antialiasing: samples per pixel on an ordered grid (default: the scene file's, else 1)")
    p.add_argument("--fit", action="store_true",
                   help="replace the camera by one that frames the whole scene (Camera.fit), looking the same way")
    p.add_argument("--toon-bands", type=_toon_bands, metavar="E1,E2,...",
                   help="toon band lower edges of L.N in [0, 1], e.g. 0.25,0.5,0.75 (default: the lecture's "
                        "0.75/0.5/0.25/0 table)")
    if not encoding:
        return
    group = p.add_mutually_exclusive_group()
    group.add_argument("--encoding", choices=ENCODINGS, default=None,
                       help=f"colour encoding of 8- and 16-bit images (default: {DEFAULT_ENCODING})")
    group.add_argument("--srgb", dest="encoding", action="store_const", const="srgb", help="same as --encoding srgb")
    group.add_argument("--linear", dest="encoding", action="store_const", const="linear",
                       help="same as --encoding linear: the lighting's values, clamped")
    p.add_argument("--exposure", type=float, default=0.0, metavar="STOPS",
                   help="scale the linear colour by 2**STOPS before encoding (default 0)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    parser = _Parser(prog="clshade", description="Deferred shading of triangle meshes on OpenCL.",
                     epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"clshade {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("render", help="render a scene file to an image",
                       description="Render SCENE.toml to an image (PNG, JPEG, BMP, WebP, TIFF, OpenEXR, .npy) "
                                   "with one shading mode.")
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

    p = sub.add_parser("demo", help="render the demo scene in all modes (see python -m clshade.demo -h)",
                       description="Render the demo scene in all four modes and Gouraud minus Phong; "
                                   "the arguments go to python -m clshade.demo.")
    p.add_argument("rest", nargs=argparse.REMAINDER, metavar="[--out DIR] [--size WxH] [--device NAME]",
                   help="the demo's options: output folder (default out/demo), image size (default 800x600), "
                        "OpenCL device name substring")
    p.set_defaults(func=_demo)
    return parser


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _terminated(signum, _frame):
    raise SystemExit(128 + signum)


def _terminate_cleanly():
    """SIGTERM as an exception, so that a file being written is cleaned up
    (clshade.atomicio) and the old one kept, as for Ctrl-C; the default
    handler would end the process at once.  Returns a function that puts
    the previous handler back (main's caller may be a longer-lived program)."""
    import signal
    import threading
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        previous = signal.signal(signal.SIGTERM, _terminated)
        return lambda: signal.signal(signal.SIGTERM, previous)
    return lambda: None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["bench"], ["demo"]) and argv[1:2] not in (["-h"], ["--help"]):
        # everything after the command belongs to the benchmark or the demo, options included
        args = argparse.Namespace(rest=argv[1:], func=_bench if argv[0] == "bench" else _demo)
    else:
        args = build_parser().parse_args(argv)
    restore = _terminate_cleanly()
    try:
        return args.func(args)
    except (ValidationError, DeviceError, OSError, ImportError) as exc:
        print(f"clshade: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("clshade: interrupted", file=sys.stderr)
        return 130
    finally:
        restore()


if __name__ == "__main__":
    raise SystemExit(main())
