"""The demo: a small scene in all four shading modes, and Gouraud minus Phong.

    python -m clshade.demo [--out DIR] [--size 800x600] [--device NAME]

Writes flat.png, gouraud.png, phong.png, toon.png and gouraud_minus_phong.png
(the absolute difference, scaled so its maximum is white) and prints the
per-stage timings of each mode (the second of two renders: kernels built)."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from . import shapes
from .render import Renderer
from .settings import SHADINGS
from .scene import Camera, Material, Object, PointLight, Scene, SpotLight
from .transforms import rotation, scaling, translation


def demo_scene() -> Scene:
    """Sphere, torus, pyvista's bundled nut and a floor; a point light and a spotlight."""
    gold = Material(ambient=(0.25, 0.2, 0.07), diffuse=(0.75, 0.6, 0.23), specular=(0.63, 0.56, 0.37),
                    shininess=51.2)
    red = Material(ambient=(0.2, 0.02, 0.02), diffuse=(0.8, 0.1, 0.1), specular=(1, 1, 1), shininess=100)
    blue = Material(ambient=(0.02, 0.05, 0.2), diffuse=(0.2, 0.35, 0.9), specular=(0.8, 0.8, 0.8), shininess=20)
    floor = Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.55, 0.55, 0.5), specular=(0.2, 0.2, 0.2), shininess=8)
    objects = [
        Object(shapes.sphere(0.8, theta=24, phi=12), red, translation((-1.9, 0.8, 0))),
        Object(shapes.torus(0.75, 0.28, u=28, v=14), gold,
               translation((0, 0.9, 0)) @ rotation(-60, (1, 0, 0))),
        Object(shapes.bundled("nut"), blue, translation((1.9, 0.8, 0)) @ scaling(0.9) @ rotation(-90, (1, 0, 0))),
        Object(shapes.plane(8.0, 16), floor, translation((0, 0, 0))),
    ]
    lights = [
        PointLight((3.0, 5.0, 4.0), ambient=(0.15, 0.15, 0.15), diffuse=(0.8, 0.8, 0.8),
                   specular=(1, 1, 1), attenuation=(1.0, 0.02, 0.005)),
        SpotLight((-1.0, 4.0, 2.5), direction=(0.1, -1.0, -0.6), cutoff=28, exponent=8,
                  ambient=(0, 0, 0), diffuse=(0.7, 0.6, 0.4), specular=(0.8, 0.7, 0.5)),
    ]
    camera = Camera.look_at(eye=(0.0, 3.0, 6.5), at=(0.0, 0.6, 0.0), up=(0, 1, 0), fov_y=45)
    return Scene(objects, lights, camera, background=(0.05, 0.06, 0.08, 1.0))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m clshade.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--size", default="800x600", help="WIDTHxHEIGHT (default 800x600)")
    parser.add_argument("--device", default=None, help="OpenCL device or platform name substring")
    args = parser.parse_args(argv)
    width, height = (int(s) for s in args.size.lower().split("x"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(args.device)
    scene = demo_scene()
    print(f"device: {renderer}")
    print(f"scene: {sum(o.mesh.n_faces for o in scene.objects)} triangles, {len(scene.lights)} lights, "
          f"{width}x{height}")
    stages = ("build", "raster", "upload", "shade", "download", "total")
    print(f"{'mode':<9}" + "".join(f"{s:>10}" for s in stages) + "   (ms; build from the first render)")
    frames = {}
    for shading in SHADINGS:
        first = renderer.render(scene, width, height, shading=shading)
        frame = renderer.render(scene, width, height, shading=shading)
        frame.save(out / f"{shading}.png")
        frames[shading] = frame
        row = dict(frame.timings, build=first.timings["build"])
        print(f"{shading:<9}" + "".join(f"{row[s] * 1e3:>10.1f}" for s in stages))
    diff = np.abs(frames["gouraud"].color[..., :3] - frames["phong"].color[..., :3]).max(axis=-1)
    peak = float(diff.max())
    from .atomicio import write_png
    img = np.clip(diff / (peak if peak > 0 else 1.0), 0, 1)
    write_png(out / "gouraud_minus_phong.png", (img * 255 + 0.5).astype(np.uint8), "L")
    print(f"gouraud vs phong: max |difference| {peak:.4f}, mean {float(diff.mean()):.5f}")
    print(f"wrote {', '.join(s + '.png' for s in SHADINGS)}, gouraud_minus_phong.png to {out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
