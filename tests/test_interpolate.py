"""Per-pixel frames of a new G-buffer interpolate each pixel's position and
normal inside the lighting kernel (shade_barycentrics, kernels/shade_pixels.cl)
from the face ids, barycentrics and vertices: the same values, bit for bit,
as the host's GBuffer.position_planes / normal_planes, so the image equals
shade_pixels' on the host's planes (a relit G-buffer) whichever side
interpolated."""
import numpy as np
import pytest

import clshade
from clshade import shapes

from conftest import simple_scene


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("shading", ["phong", "toon"])
@pytest.mark.parametrize("mesh", [shapes.torus(), shapes.sphere(1.0, 24, 12)], ids=["torus", "sphere"])
@pytest.mark.parametrize("size", [(64, 48), (61, 47)], ids=["64x48", "61x47"])
def test_kernel_interpolation_equals_the_host_planes_bit_for_bit(renderer, precision, shading, mesh, size):
    scene = simple_scene(mesh=mesh)
    frame = renderer.render(scene, *size, shading=shading, precision=precision)
    assert {"position", "normal"} <= frame.gbuffer.pending          # the host has not interpolated
    assert frame.gbuffer.covered.any() and not frame.gbuffer.covered.all()
    # relighting the same G-buffer reads the host's planes (made now) with shade_pixels
    frame.gbuffer.position_planes
    assert not {"position", "normal"} & frame.gbuffer.pending
    again = renderer.render(scene, *size, shading=shading, precision=precision, gbuffer=frame.gbuffer)
    assert frame.color.dtype == again.color.dtype
    assert np.array_equal(frame.color.view(np.uint8), again.color.view(np.uint8))


def test_fast_precision_interpolates_within_its_contract(renderer):
    # -cl-fast-relaxed-math may reassociate the interpolation: within the fast contract
    scene = simple_scene(mesh=shapes.torus())
    frame = renderer.render(scene, 64, 48, precision="fast")
    again = renderer.render(scene, 64, 48, precision="fast", gbuffer=frame.gbuffer)
    np.testing.assert_allclose(frame.color, again.color, rtol=0, atol=3e-5)


@pytest.mark.parametrize("precision", ["float", "double"])
def test_tiled_frames_interpolate_on_the_device_too(renderer, precision):
    # the culling boxes come from the barycentrics on the host (no planes made), the lighting
    # kernel interpolates: the frame a relight of the host's planes gives, bit for bit
    lights = [clshade.PointLight((x, 1.0, 2.0), range=1.5) for x in (-1.0, 0.0, 1.0)]
    scene = simple_scene(mesh=shapes.torus(), lights=lights)
    tiled = renderer.render(scene, 64, 48, tiled=True, precision=precision)
    assert tiled.plan.tiled
    assert {"position", "normal"} <= tiled.gbuffer.pending
    brute = renderer.render(scene, 64, 48, tiled=False, precision=precision)
    np.testing.assert_allclose(tiled.color, brute.color, rtol=0, atol=1e-6)
    tiled.gbuffer.position_planes
    again = renderer.render(scene, 64, 48, tiled=True, precision=precision, gbuffer=tiled.gbuffer)
    assert np.array_equal(tiled.color.view(np.uint8), again.color.view(np.uint8))


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat", "toon"])
def test_copying_buffers_as_on_a_gpu_gives_the_zero_copy_frame(renderer, shading):
    # GPUs get copies of the host arrays (CL_MEM_COPY_HOST_PTR) where CPU
    # devices use them in place; the path is the same on PoCL when forced.
    scene = simple_scene(mesh=shapes.torus())
    copying = clshade.Renderer(renderer.device, zero_copy=False)
    want = renderer.render(scene, 64, 48, shading=shading)
    got = copying.render(scene, 64, 48, shading=shading)
    assert np.array_equal(got.color, want.color)
