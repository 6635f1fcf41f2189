"""Per-pixel frames interpolate the G-buffer's position and normal planes on
the device (kernels/interpolate.cl): the same planes, bit for bit, as the
host's GBuffer.position_planes / normal_planes, so a frame does not depend on
which side made them."""
import numpy as np
import pyopencl as cl
import pytest

import clshade
from clshade import shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize

from conftest import simple_scene

REAL = {"float": np.float32, "double": np.float64}


def device_planes(renderer, geom, gb, real):
    """Run interpolate_gbuffer on gb's face ids and barycentrics: (position, normal) planes, (3, H, W) each."""
    options = ("-DCLSHADE_DOUBLE",) if real == np.float64 else ()
    kernel = renderer.programs.kernels("interpolate.cl", options)["interpolate_gbuffer"]
    n = gb.face_id.size
    out = [np.full(3 * n, np.nan, dtype=real) for _ in range(2)]
    bufs = [cl.Buffer(renderer.context, cl.mem_flags.WRITE_ONLY, size=o.nbytes) for o in out]
    args = [np.ascontiguousarray(a) for a in (gb.face_id.reshape(-1), gb.bary_planes.reshape(-1),
                                              geom.faces.reshape(-1), geom.vertices.astype(real),
                                              geom.vertex_normals.astype(real))]
    ins = [cl.Buffer(renderer.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a) for a in args]
    kernel(renderer.queue, (n,), None, np.int32(n), *ins, *bufs)
    for o, b in zip(out, bufs):
        cl.enqueue_copy(renderer.queue, o, b)
    renderer.queue.finish()
    return [o.reshape(gb.bary_planes.shape) for o in out]


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("mesh", [shapes.torus(), shapes.sphere(1.0, 24, 12)], ids=["torus", "sphere"])
def test_device_planes_are_the_gbuffer_planes_bit_for_bit(renderer, precision, mesh):
    real = REAL[precision]
    scene = simple_scene(mesh=mesh)
    geom = eye_space_geometry(scene)
    gb = rasterize(geom, scene.camera.projection_matrix(64 / 48), 64, 48, dtype=real, attributes=False)
    position, normal = device_planes(renderer, geom, gb, real)
    assert gb.covered.any() and not gb.covered.all()
    for got, want in ((position, gb.position_planes), (normal, gb.normal_planes)):
        assert got.dtype == want.dtype
        assert np.array_equal(got, want)
        assert np.array_equal(np.signbit(got), np.signbit(want))      # zeros too, where no face covers
        assert np.all(got[:, ~gb.covered] == 0)


def test_phong_frames_interpolate_on_the_device_and_leave_the_host_planes_lazy(renderer):
    scene = simple_scene(mesh=shapes.torus())
    frame = renderer.render(scene, 64, 48)
    assert frame.timings["interpolate"] > 0
    assert {"position", "normal"} <= frame.gbuffer.pending          # the host has not interpolated
    # relighting with the host's planes (made now) gives the same image
    frame.gbuffer.position_planes
    again = renderer.render(scene, 64, 48, gbuffer=frame.gbuffer)
    assert again.timings["interpolate"] == 0
    assert np.array_equal(frame.color, again.color)


def test_tiled_frames_take_the_planes_from_the_host(renderer):
    # tiled shading culls lights per tile with the position planes on the host first
    lights = [clshade.PointLight((x, 1.0, 2.0), range=1.5) for x in (-1.0, 0.0, 1.0)]
    scene = simple_scene(mesh=shapes.torus(), lights=lights)
    tiled = renderer.render(scene, 64, 48, tiled=True)
    brute = renderer.render(scene, 64, 48, tiled=False)
    assert tiled.timings["interpolate"] == 0 and brute.timings["interpolate"] > 0
    np.testing.assert_allclose(tiled.color, brute.color, rtol=0, atol=1e-6)


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat", "toon"])
def test_copying_buffers_as_on_a_gpu_gives_the_zero_copy_frame(renderer, shading):
    # GPUs get copies of the host arrays (CL_MEM_COPY_HOST_PTR) where CPU
    # devices use them in place; the path is the same on PoCL when forced.
    scene = simple_scene(mesh=shapes.torus())
    copying = clshade.Renderer(renderer.device, zero_copy=False)
    want = renderer.render(scene, 64, 48, shading=shading)
    got = copying.render(scene, 64, 48, shading=shading)
    assert np.array_equal(got.color, want.color)
