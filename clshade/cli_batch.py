"""The command line's batch subcommands: ``clshade animate`` and ``clshade sweep``.

Both render through clshade.batch.render_many, on a local process pool
(``--workers N``) or a Dask scheduler (``--scheduler ADDRESS``), with a
progress bar on stderr.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from .errors import ValidationError


def _workers(text: str) -> int:
    if not re.fullmatch(r"\s*\d+\s*", text) or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return int(text)


def _frames(text: str) -> int:
    return _workers(text)


def _vector(text: str) -> tuple:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected 3 numbers such as 0,1,0, got {text!r}")
    return values


def _split_values(text: str) -> list:
    """'1,10,[1,0,0]' -> ['1', '10', '[1,0,0]']: commas outside brackets and quotes."""
    items, depth, quote, start = [], 0, None, 0
    for i, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [s.strip() for s in items]


def parse_param(text: str) -> tuple:
    """'materials.gold.shininess=1,10,100' -> ('materials.gold.shininess', [1, 10, 100]).

    Each value is read as a TOML value (numbers, true/false, "strings",
    [arrays]); a bare word such as toon is taken as a string."""
    import tomllib
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not name or not rest.strip():
        raise ValidationError(f"--param: expected NAME=V1,V2,... such as materials.gold.shininess=1,10,100, "
                              f"got {text!r}")
    values = []
    for item in _split_values(rest):
        if not item:
            raise ValidationError(f"--param: empty value in {text!r}")
        try:
            values.append(tomllib.loads(f"v = {item}")["v"])
        except tomllib.TOMLDecodeError:
            if re.fullmatch(r"[A-Za-z_][\w-]*", item):
                values.append(item)
            else:
                raise ValidationError(f"--param: {name}: cannot read the value {item!r} (expected a number, "
                                      f"true/false, a word, or an [array])") from None
    return name, values


def _client(args):
    """A dask.distributed Client for --scheduler, or None."""
    if not args.scheduler:
        return None
    if args.workers is not None:
        raise ValidationError("--workers: give --workers (a local pool) or --scheduler (a Dask cluster), not both")
    try:
        from distributed import Client
    except ImportError:
        raise ImportError("--scheduler needs Dask: pip install 'clshade[dask]'") from None
    return Client(args.scheduler)


def _settings(sf, args) -> dict:
    return {k: getattr(args, k) for k in ("shading", "specular", "precision", "rasterizer")
            if getattr(args, k, None) is not None}


def _run(args, jobs, output, fps):
    from .animate import render_to
    from .batch import BatchError
    client = _client(args)
    try:
        written = render_to(jobs, output, fps=fps, client=client, workers=args.workers, device=args.device,
                            progress=not args.no_progress)
    except BatchError as exc:
        for failure in exc.failures:
            print(f"clshade: error: {failure}", file=sys.stderr)
        others = "none was written" if len(exc.failures) == exc.total else "the others were written"
        print(f"clshade: error: {len(exc.failures)} of {exc.total} frames failed; {others}", file=sys.stderr)
        return 1
    finally:
        if client is not None:
            client.close()
    n = len(written) if isinstance(written, list) else len(jobs)
    where = f"{written[0].parent}/ ({n} PNG files)" if isinstance(written, list) else f"{written}"
    print(f"wrote {where}: {n} frames")
    return 0


def _animate(args) -> int:
    from .animate import orbit
    from .batch import _scene_file
    sf = _scene_file(args.scene)       # read once: orbit and the local workers take it from the same cache
    width, height = args.size if args.size is not None else (sf.width, sf.height)
    jobs = orbit(args.scene, args.frames, axis=args.axis, elevation=args.elevation,
                 center="bounds" if args.center_bounds else "camera", degrees=args.degrees,
                 width=width, height=height, settings=_settings(sf, args))
    return _run(args, jobs, args.output, args.fps)


def _sweep(args) -> int:
    from .animate import sweep
    from .batch import _scene_file
    sf = _scene_file(args.scene)       # read once: sweep and the local workers take it from the same cache
    width, height = args.size if args.size is not None else (sf.width, sf.height)
    name, values = parse_param(args.param)
    jobs = sweep(args.scene, name, values, width=width, height=height, settings=_settings(sf, args))
    out = Path(args.output)
    if out.suffix.lower() not in (".mp4", ".gif"):
        out = str(out / (re.sub(r"[^\w.-]+", "_", name) + "_{:03d}.png"))
    return _run(args, jobs, out, args.fps)


def _batch_options(p) -> None:
    p.add_argument("--workers", type=_workers, metavar="N",
                   help="local worker processes (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler, e.g. tcp://host:8786 (needs clshade[dask])")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of an MP4 or GIF (default 30)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parsers(sub, add_scene_options) -> None:
    """Add animate and sweep to the subparsers sub (add_scene_options: cli's shared scene options)."""
    p = sub.add_parser("animate", help="a turntable of a scene file: MP4, GIF or numbered PNGs",
                       description="Render a turntable of SCENE.toml: the camera's eye orbits its target "
                                   "(or the scene's bounding-box centre). -o OUT.mp4 or OUT.gif writes a "
                                   "video (needs clshade[animate]); any other -o is a folder of numbered PNGs.")
    add_scene_options(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="OUT.mp4, OUT.gif or a folder")
    p.add_argument("--frames", type=_frames, default=120, metavar="N", help="frames of the turn (default 120)")
    p.add_argument("--orbit", action="store_true", help="orbit the camera (the only animation there is)")
    p.add_argument("--axis", type=_vector, default=(0.0, 1.0, 0.0), metavar="X,Y,Z",
                   help="orbit axis (default 0,1,0)")
    p.add_argument("--elevation", type=float, default=None, metavar="DEG",
                   help="eye elevation above the plane across the axis (default: the camera's)")
    p.add_argument("--degrees", type=float, default=360.0, help="angle of the whole orbit (default 360)")
    p.add_argument("--center-bounds", action="store_true",
                   help="orbit the centre of the objects' bounding box instead of the camera's target")
    _batch_options(p)
    p.set_defaults(func=_animate)

    p = sub.add_parser("sweep", help="render a scene file once per value of one parameter",
                       description="Render SCENE.toml once per value of --param NAME=V1,V2,... (a dotted "
                                   "path: materials.NAME.FIELD, objects[I].material.FIELD, lights[I].FIELD, "
                                   "camera.FIELD, render.KEY) into a folder of PNGs (or an MP4 or GIF).")
    add_scene_options(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="a folder (or OUT.mp4, OUT.gif)")
    p.add_argument("--param", required=True, metavar="NAME=V1,V2,...",
                   help="e.g. materials.gold.shininess=1,10,100,1000 or render.shading=flat,phong")
    _batch_options(p)
    p.set_defaults(func=_sweep)
