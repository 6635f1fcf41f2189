"""Hard-case report: every case of the numerical contract on the float, fast
and double builds, with finiteness and the max error against the float64
reference (relative to max(1, |value|)), and whether the agreed answer holds.

    python bench/hardcases.py [--device NAME] [--markdown]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import clshade  # noqa: E402
from clshade import reference, shapes  # noqa: E402
from clshade.device import describe  # noqa: E402
from clshade.hardcases import CASES  # noqa: E402
from clshade.transforms import scaling, translation  # noqa: E402

BUILDS = ("float", "fast", "double")
TOL = {"float": 1e-5, "fast": 5e-5, "double": 1e-9}


def _scene(mesh, camera, lights, model=None):
    return clshade.Scene([clshade.Object(mesh, clshade.Material(shininess=40), model)], lights, camera)


def scene_cases():
    """Geometric hard cases rendered whole (name, scene, width, height, shading)."""
    cam = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0))
    sphere = shapes.sphere(1.0, 32, 16)
    shift = np.array([1e7, -1e7, 1e7])
    degenerate = clshade.Mesh(np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0], [0, 1, 0], [0.5, 0.5, 0]], float),
                              np.array([[0, 1, 2], [2, 3, 2], [4, 4, 4], [0, 1, 1]]))
    return [
        ("light inside a mesh", _scene(sphere, cam, [clshade.PointLight((0, 0, 0))]), 64, 64, "phong"),
        ("camera inside a mesh", _scene(shapes.sphere(2.0, 32, 16),
                                        clshade.Camera.look_at((0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=90, near=0.05),
                                        [clshade.PointLight((0, 0.5, 0))]), 64, 48, "phong"),
        ("mesh crossing the near plane", _scene(sphere, clshade.Camera.look_at((0, 0, 0.9), (0, 0, 0), (0, 1, 0),
                                                                               near=0.5),
                                                [clshade.PointLight((2, 3, 4))]), 64, 48, "phong"),
        ("world offset 1e7, camera close", _scene(shapes.torus(), clshade.Camera.look_at(
            tuple(shift + (0, 0.5, 3.5)), tuple(shift), (0, 1, 0)), [clshade.PointLight(tuple(shift + (2, 3, 4)))],
            translation(shift)), 64, 48, "phong"),
        ("sub-pixel triangles (80k)", _scene(shapes.sphere(1.0, 400, 200), cam, [clshade.PointLight((2, 3, 4))]),
         48, 48, "gouraud"),
        ("zero-area and coincident", _scene(degenerate, cam, [clshade.PointLight((0, 0, 3))]), 48, 48, "gouraud"),
        ("non-uniform scale", _scene(sphere, cam, [clshade.PointLight((2, 3, 4))], scaling((1.6, 0.4, 1.0))),
         64, 64, "phong"),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    args = parser.parse_args(argv)
    renderer = clshade.Renderer(args.device)
    print(f"device: {describe(renderer.device)}")
    print(f"tolerances: float {TOL['float']:g}, fast {TOL['fast']:g}, double {TOL['double']:g}\n")
    header = "| case | finite (float/fast/double) | max err float | max err fast | max err double | agreed answer |"
    print(header)
    print("|" + "---|" * 6)
    failures = 0
    for case in CASES:
        p, n = case.arrays()
        want = reference.shade_points(p, n, case.material, case.lights, specular=case.specular)
        scale = np.maximum(1.0, np.abs(want))
        finite, errs, ok = [], [], True
        for b in BUILDS:
            got = renderer.shade_points(p, n, case.material, case.lights, specular=case.specular, precision=b)
            finite.append("yes" if np.all(np.isfinite(got)) else "NO")
            err = float(np.max(np.abs(got - want) / scale))
            errs.append(err)
            ok &= err <= TOL[b] and finite[-1] == "yes"
            if case.expect is not None:
                ok &= bool(np.all(np.abs(got - np.asarray(case.expect)) <= TOL[b] * np.maximum(1, np.abs(want))))
        agreed = "-" if case.expect is None else ("holds" if ok else "FAILS")
        failures += not ok
        print(f"| {case.name} | {'/'.join(finite)} | " + " | ".join(f"{e:.1e}" for e in errs) + f" | {agreed} |")
    for name, scene, w, h, shading in scene_cases():
        want, _ = reference.render(scene, w, h, shading=shading)
        scale = np.maximum(1.0, np.abs(want))
        finite, errs = [], []
        for b in BUILDS:
            got = renderer.render(scene, w, h, shading=shading, precision=b).color
            finite.append("yes" if np.all(np.isfinite(got)) else "NO")
            errs.append(float(np.max(np.abs(got - want) / scale)))
        bad = any(f != "yes" for f in finite) or any(e > TOL[b] for e, b in zip(errs, BUILDS))
        failures += bad
        print(f"| {name} ({shading} frame {w}x{h}) | {'/'.join(finite)} | "
              + " | ".join(f"{e:.1e}" for e in errs) + f" | {'FAILS' if bad else 'finite, agrees'} |")
    print(f"\n{len(CASES) + len(scene_cases())} cases, {failures} failing")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
