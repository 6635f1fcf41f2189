"""Which host rasterizers this clshade offers, found at run time.

The bench measures only what a user can reach through clshade's public
interface, so nothing here patches or imports private code:

- raster backends: `clshade.raster.rasterize(..., backend=NAME)`.  "numpy"
  is always there (a rasterize without a `backend` parameter is numpy);
  "numba" is listed when rasterize takes backend="numba" and a first small
  call succeeds (numba missing or the backend refused: the reason is kept);
- the frame switch: `Renderer(rasterizer=NAME)` or `render(...,
  rasterizer=NAME)`.  Until clshade has one, only the default rasterizer
  runs in whole frames, and the records say so.
"""
from __future__ import annotations

import functools
import inspect
import time

import numpy as np

import clshade
from clshade import raster

CANDIDATES = ("numpy", "numba")


def _parameter(fn, name):
    try:
        return inspect.signature(fn).parameters.get(name)
    except (TypeError, ValueError):
        return None


def _tiny_scene_geometry():
    """A small sphere in eye space and its projection: a cheap first call."""
    from clshade import shapes
    from clshade.geometry import eye_space_geometry
    scene = clshade.Scene([clshade.Object(shapes.sphere(1.0, 8, 4))], [clshade.PointLight((1, 1, 1))],
                          clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
    return eye_space_geometry(scene), scene.camera.projection_matrix(1.0)


@functools.lru_cache(maxsize=None)
def raster_backends() -> tuple:
    """((name, ...) that run, {name: why not} for those that do not)."""
    param = _parameter(raster.rasterize, "backend")
    if param is None:
        return ("numpy",), {"numba": "clshade.raster.rasterize has no backend parameter"}
    geom, proj = _tiny_scene_geometry()
    ok, missing = [], {}
    for name in CANDIDATES:
        try:
            raster.rasterize(geom, proj, 16, 16, backend=name)
            why_not = _ready(name, geom, proj)
        except Exception as exc:          # numba not installed, backend refused: say why
            why_not = f"{type(exc).__name__}: {exc}"
        if why_not:
            missing[name] = why_not
        else:
            ok.append(name)
    return tuple(ok), missing


READY_TIMEOUT_S = 600


def _ready(name, geom, proj) -> str | None:
    """None once `name` makes G-buffers itself in every configuration the
    suites time (float and double planes, with and without the attributes
    made on the host), or why not.  A compiled backend compiles on a thread
    of its own while rasterize answers with numpy (GBuffer.rasterizer says
    which made a G-buffer): timed calls must not be those."""
    t0 = time.perf_counter()
    for dtype in (np.float32, np.float64):
        for attributes in (False, True):
            while True:
                gb = raster.rasterize(geom, proj, 16, 16, dtype=dtype, attributes=attributes, backend=name)
                made_by = getattr(gb, "rasterizer", name) or name    # an older clshade does not say
                if made_by == name:
                    break
                if time.perf_counter() - t0 > READY_TIMEOUT_S:
                    return f"still rasterized by {made_by} after {READY_TIMEOUT_S} s"
                time.sleep(0.05)
    return None


def default_backend() -> str:
    """The backend a plain rasterize call uses, as its signature says."""
    param = _parameter(raster.rasterize, "backend")
    if param is None:
        return "numpy"
    return param.default if isinstance(param.default, str) else repr(param.default)


def rasterize(backend: str):
    """clshade.raster.rasterize with the backend chosen (no backend argument
    for numpy where rasterize has none)."""
    if _parameter(raster.rasterize, "backend") is None:
        if backend != "numpy":
            raise ValueError(f"raster backend {backend!r}: this clshade has numpy only")
        return raster.rasterize
    return functools.partial(raster.rasterize, backend=backend)


def frame_switch() -> str | None:
    """'Renderer' (Renderer(rasterizer=...)), 'render' (render(...,
    rasterizer=...)) or None: where a whole frame's rasterizer is chosen."""
    if _parameter(clshade.Renderer.__init__, "rasterizer") is not None:
        return "Renderer"
    if _parameter(clshade.Renderer.render, "rasterizer") is not None:
        return "render"
    return None


def frame_choices() -> list:
    """The rasterizers whole frames can be timed with: [None] (the default
    only) without a public switch, else every working backend."""
    if frame_switch() is None:
        return [None]
    return list(raster_backends()[0])


def record() -> dict:
    """What the results say about rasterizers: backends found, why others are
    missing, the default, and the frame switch."""
    ok, missing = raster_backends()
    try:
        import numba
        numba_version = numba.__version__
    except Exception as exc:            # absent or broken: recorded, not fatal
        numba_version = f"unavailable ({type(exc).__name__}: {exc})"
    return {"raster_backends": list(ok), "raster_backends_missing": missing,
            "raster_default": default_backend(), "frame_switch": frame_switch(), "numba": numba_version}


def renderer_for(ctx, rasterizer):
    """(renderer, render keyword arguments) that render whole frames with
    `rasterizer` (None: the context's renderer and clshade's default)."""
    if rasterizer is None:
        return ctx.renderer, {}
    switch = frame_switch()
    if switch == "Renderer":
        from .common import KernelTimer
        if rasterizer not in ctx.renderers:        # one per rasterizer: its kernels build once
            ctx.renderers[rasterizer] = KernelTimer(ctx.device, rasterizer=rasterizer)
        return ctx.renderers[rasterizer], {}
    if switch == "render":
        return ctx.renderer, {"rasterizer": rasterizer}
    raise ValueError(f"rasterizer {rasterizer!r}: clshade has no public rasterizer switch")


def label(rasterizer) -> str:
    return "default" if rasterizer is None else rasterizer
