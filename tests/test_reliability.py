"""Faults found by trying to break clshade (issue 15): crashes, lost files,
wrong images, unbounded resources, unclear errors.  Each test fails on the
code before its fix."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import clshade
from clshade import reference
from clshade.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]


def run_python(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """code in a fresh interpreter (a crash there must not take the test run down)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(ROOT))


# -- item 2: no points, fewer points than a work-item's width ---------------------------

def test_shade_points_with_no_points_does_not_corrupt_the_heap():
    # the kernel's last work-item shifted back by VW from n = 0 and wrote far
    # outside its buffer: the process aborted later (munmap_chunk, or SIGSEGV)
    r = run_python("""
        import numpy as np, clshade
        R = clshade.Renderer()
        light = [clshade.PointLight((2, 3, 4))]
        for precision in ("float", "double"):
            out = R.shade_points(np.zeros((0, 3)), np.zeros((0, 3)), clshade.Material(), light,
                                 precision=precision)
            assert out.shape == (0, 4), out.shape
        # and the process goes on working
        p = np.tile([0.0, 0.0, -1.0], (9, 1))
        out = R.shade_points(p, -p, clshade.Material(), light)
        assert out.shape == (9, 4) and np.all(np.isfinite(out))
        print("ok")
    """)
    assert r.returncode == 0 and r.stdout.strip() == "ok", (r.returncode, r.stderr[-2000:])


@pytest.mark.parametrize("n", [1, 7, 8, 9, 15, 17])
def test_shade_points_counts_around_the_vector_width(renderer, n):
    rng = np.random.default_rng(n)
    p = rng.normal(size=(n, 3)) - [0, 0, 3]
    nn = rng.normal(size=(n, 3))
    lights = [clshade.PointLight((2, 3, 4))]
    got = renderer.shade_points(p, nn, clshade.Material(), lights)
    want = reference.shade_points(p, nn, clshade.Material(), lights)
    np.testing.assert_allclose(got, want, atol=1e-5)
