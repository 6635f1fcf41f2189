"""Every kernel variant's small frames on Oclgrind and on the reference device.

Run by tests/test_oclgrind.py in subprocesses, because Oclgrind reports what
it finds (invalid or out-of-bounds accesses, uninitialised values, data
races, reads of write-only buffers) on the process's stderr, not through
OpenCL:

    python tests/oclgrind_frames.py --list
    python tests/oclgrind_frames.py OUT.npz CASE [REFERENCE_DEVICE]

--list prints every case name.  Otherwise one case runs: OUT.npz gets
"oclgrind" and "reference" arrays, the same call on both devices (the
reference device, PoCL by default, gets Oclgrind's points per work-item,
so both run the same code).  One case per process: Oclgrind 21.10's
uninitialised-value check misreports a buffer that reuses the address of a
smaller one released before (docs/devices.md).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import clshade  # noqa: E402
from clshade import shapes  # noqa: E402
from clshade.transforms import translation  # noqa: E402

WIDTH, HEIGHT = 24, 16        # 24: a multiple of 8, so tiled frames run 8-wide too


def scene(ranged: bool) -> clshade.Scene:
    """Two materials, every light kind, attenuation and specular; with ranged,
    range-limited lights as well (what tiled shading culls)."""
    objs = [clshade.Object(shapes.sphere(0.8, 12, 6), clshade.Material(shininess=30), translation((-0.6, 0, 0))),
            clshade.Object(shapes.torus(0.5, 0.2, 12, 6),
                           clshade.Material(diffuse=(0.3, 0.4, 0.9), specular=(0.8, 0.8, 0.8), shininess=12),
                           translation((0.7, 0, 0)))]
    lights = [clshade.PointLight((2, 3, 4), attenuation=(1, 0.05, 0.01)),
              clshade.SpotLight((0, 3, 1), direction=(0, -1, -0.3), cutoff=35, exponent=4, ambient=(0, 0, 0)),
              clshade.PointLight((-1, 0.5, 0.5, 0), diffuse=(0.2, 0.2, 0.3))]
    if ranged:
        lights += [clshade.PointLight((x, 0.5, 1.0), diffuse=(0.3, 0.2, 0.1), range=1.5) for x in (-1.0, 0.0, 1.0)]
    cam = clshade.Camera.look_at((0, 0.8, 3.5), (0, 0, 0), (0, 1, 0), fov_y=45)
    return clshade.Scene(objs, lights, cam, background=(0.1, 0.1, 0.12, 1))


def cases():
    """(name, callable(renderer) -> array) for every variant."""
    out = []
    for precision in clshade.PRECISIONS:
        for specialize in (True, False):
            for shading in clshade.SHADINGS:
                tiled_choices = (False, True) if shading in ("phong", "toon") else (False,)
                for tiled in tiled_choices:
                    name = f"{shading}-{precision}-{'specialised' if specialize else 'uber'}" + (
                        "-tiled" if tiled else "")
                    sc = scene(ranged=tiled)
                    out.append((name, lambda r, sc=sc, s=shading, p=precision, sp=specialize, t=tiled: r.render(
                        sc, WIDTH, HEIGHT, shading=s, precision=p, specialize=sp, tiled=t).color))
        rng = np.random.default_rng(7)
        pts, nrm = rng.normal(size=(37, 3)) + (0, 0, -3), rng.normal(size=(37, 3))
        lights = scene(ranged=True).lights
        out.append((f"shade_points-{precision}", lambda r, p=precision: r.shade_points(
            pts, nrm, clshade.Material(shininess=20), lights, precision=p)))
        if precision != "fast":
            fid = rng.integers(-1, 5, size=50)
            bary = rng.dirichlet((1, 1, 1), size=50)
            faces = rng.integers(0, 9, size=(5, 3))
            colors = rng.uniform(size=(9, 4))
            out.append((f"interpolate_colors-{precision}", lambda r, p=precision: r.interpolate_colors(
                fid, bary, faces, colors, precision=p)))
    return out


def runs() -> dict:
    """{case name: (callable, points per work-item)}: every case at Oclgrind's
    default points per work-item (1), and the modes' specialised float
    frames 8-wide too."""
    out = {name: (fn, None) for name, fn in cases()}
    out.update({f"{name}-8wide": (fn, 8) for name, fn in cases()
                if name.startswith(clshade.SHADINGS) and "-float-specialised" in name})
    return out


def main(argv) -> int:
    table = runs()
    if argv[1:] == ["--list"]:
        print("\n".join(table))
        return 0
    out_path, name = Path(argv[1]), argv[2]
    reference_name = (argv[3] if len(argv) > 3 else None) or None
    fn, points = table[name]
    grind = clshade.Renderer("Oclgrind")
    if points is not None:
        grind = clshade.Renderer(grind.device, target=grind.target.replace(points_per_item=points))
    reference = clshade.Renderer(reference_name)
    reference = clshade.Renderer(reference.device, target=reference.target.replace(
        points_per_item=grind.target.points_per_item))
    np.savez(out_path, oclgrind=fn(grind), reference=fn(reference))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
