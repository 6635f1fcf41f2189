"""The wheel carries the kernels: build it, install it apart from the source
tree, and render from another directory."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_with_kernels_and_renders(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    wheel = next(wheels.glob("clshade-*.whl"))
    import zipfile
    names = zipfile.ZipFile(wheel).namelist()
    for kernel in ("clshade/kernels/lighting.h", "clshade/kernels/shade_pixels.cl", "clshade/kernels/shade_vertices.cl"):
        assert kernel in names
    target = tmp_path / "site"
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target), str(wheel)],
                          capture_output=True, text=True)
    assert inst.returncode == 0, inst.stderr
    script = textwrap.dedent("""
        import numpy as np, clshade
        from clshade.programs import kernel_dir
        print(clshade.__file__)
        print(kernel_dir())
        verts = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], float)
        scene = clshade.Scene([clshade.Object(clshade.Mesh(verts, [[0, 1, 2]]))], [clshade.PointLight((0, 0, 3))],
                              clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
        frame = clshade.Renderer().render(scene, 32, 32)
        print(int(frame.gbuffer.covered.sum()), float(frame.color[16, 16, 0]))
    """)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = dict(os.environ, PYTHONPATH=str(target))
    run = subprocess.run([sys.executable, "-c", script], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    module_file, kdir, result = run.stdout.strip().splitlines()[-3:]
    assert Path(module_file).is_relative_to(target)
    assert Path(kdir).is_relative_to(target)
    covered, red = result.split()
    assert int(covered) > 100 and float(red) > 0
