"""Shared fixtures: the OpenCL renderer (device chosen by CLSHADE_DEVICE, PoCL
by default) and small scenes.

Tolerances used across the suite (colours are in [0, 1] per light term):
FLOAT_TOL for float32 kernels against the float64 reference, DOUBLE_TOL for
the double-precision build."""
from __future__ import annotations

import numpy as np
import pytest

import clshade
from clshade import raster, rows_compiled, shapes

# The compiled rasterizer compiles on a thread of its own, and rasterize uses
# the numpy code until it is ready; the suite waits for it instead, so that a
# "numba" G-buffer is the compiled one (test_raster_compiled.py tests the wait).
raster.COMPILE_WAIT_S = None
# Likewise the vertex passes, which frames use once a thread of their own has
# compiled them: built here, so that the tests comparing them with numpy
# compare the compiled code (test_rows_compiled.py tests the not waiting).
rows_compiled.kernels()

FLOAT_TOL = 1e-5
FAST_TOL = 5e-5
DOUBLE_TOL = 1e-9

#: Every rasterizer backend the rasterizer-facing tests (analytic frames, fill
#: rule, snapping) run against.  The one place to add a backend.
RASTERIZERS = ("numpy", "numba")


@pytest.fixture(scope="session")
def renderer():
    return clshade.Renderer()


_RENDERERS: dict = {}


def renderer_for(backend: str):
    """A Renderer (one per backend per session) whose frames are rasterized by backend."""
    if backend not in _RENDERERS:
        _RENDERERS[backend] = clshade.Renderer(rasterizer=backend)
    return _RENDERERS[backend]


def rasterize_with(backend: str, geometry, projection, width, height, **kw):
    """clshade.raster.rasterize on one backend."""
    from clshade.raster import rasterize
    return rasterize(geometry, projection, width, height, backend=backend, **kw)


@pytest.fixture(params=RASTERIZERS)
def rasterizer(request):
    """The name of a rasterizer backend (each test using it runs once per backend)."""
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def simple_scene(mesh=None, material=None, lights=None, camera=None, model=None, background=(0, 0, 0, 1)):
    mesh = mesh if mesh is not None else shapes.sphere(1.0, 32, 16)
    material = material or clshade.Material(shininess=40)
    lights = lights if lights is not None else [clshade.PointLight((2.0, 3.0, 4.0))]
    camera = camera or clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), fov_y=45)
    return clshade.Scene([clshade.Object(mesh, material, model)], lights, camera, background)
