"""The kernel interface is declared once (clshade.abi): the layout the kernels
compile with is the one the host packs, and arguments go by name."""
import numpy as np
import pyopencl as cl
import pytest

import clshade
from clshade import abi, packing, programs

# Reads every field of a packed light and material record through the named
# offsets that lighting.h uses, and writes them out in the host's field order.
PROBE = """
#include "lighting.h"
__kernel void probe(__global const real *light, __global const real *material,
                    __global real *light_out, __global real *material_out, __global int *layout)
{
    const real *unused = 0;
    light_out[0] = light[LIGHT_POSITION]; light_out[1] = light[LIGHT_POSITION + 3];
    light_out[2] = light[LIGHT_DIRECTION + 1]; light_out[3] = light[LIGHT_COS_CUTOFF];
    light_out[4] = light[LIGHT_EXPONENT]; light_out[5] = light[LIGHT_ATTENUATION + 2];
    light_out[6] = light[LIGHT_IS_SPOT]; light_out[7] = light[LIGHT_RANGE];
    light_out[8] = light[LIGHT_AMBIENT + 1]; light_out[9] = light[LIGHT_DIFFUSE + 2];
    light_out[10] = light[LIGHT_SPECULAR];
    material_out[0] = material[MATERIAL_SHININESS]; material_out[1] = material[MATERIAL_ALPHA];
    material_out[2] = material[MATERIAL_KA + 2]; material_out[3] = material[MATERIAL_KD];
    material_out[4] = material[MATERIAL_KS + 1];
    layout[0] = LIGHT_STRIDE; layout[1] = MATERIAL_STRIDE; layout[2] = MATERIAL_USED;
    layout[3] = KIND_DIRECTIONAL; layout[4] = KIND_POINT; layout[5] = KIND_SPOT;
    layout[6] = (int)(ATT_MIN_DENOM * (real)1e6 + (real)0.5);
}
"""


def test_the_kernels_read_the_records_the_host_packs(renderer):
    light = clshade.SpotLight((1, 2, 3), (0, -1, 0), 30, exponent=7, ambient=(0.1, 0.2, 0.3),
                              diffuse=(0.4, 0.5, 0.6), specular=(0.7, 0.8, 0.9), attenuation=(1, 0.25, 0.125),
                              range=9.0)
    material = clshade.Material(ambient=(0.1, 0.2, 0.3), diffuse=(0.4, 0.5, 0.6, 0.75), specular=(0.7, 0.8, 0.9),
                                shininess=33)
    lights = packing.pack_lights([light], np.eye(4)).astype(np.float32)
    materials = packing.pack_materials([material]).astype(np.float32)
    assert lights.shape == (1, abi.LIGHT.stride) and materials.shape == (1, abi.MATERIAL.stride)
    kernel = renderer.programs.build("probe.cl", PROBE, ())["probe"]
    mf = cl.mem_flags
    ins = [cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in (lights, materials)]
    outs = [np.zeros(11, np.float32), np.zeros(5, np.float32), np.zeros(7, np.int32)]
    bufs = [cl.Buffer(renderer.context, mf.WRITE_ONLY, size=o.nbytes) for o in outs]
    kernel(renderer.queue, (1,), None, *ins, *bufs)
    for o, b in zip(outs, bufs):
        cl.enqueue_copy(renderer.queue, o, b)
    renderer.queue.finish()
    want_light = [1, 1, -1, light.cos_cutoff, 7, 0.125, 1, 9, 0.2, 0.6, 0.7]
    np.testing.assert_array_equal(outs[0], np.float32(want_light))
    np.testing.assert_array_equal(outs[1], np.float32([33, 0.75, 0.3, 0.4, 0.8]))
    assert outs[2].tolist() == [abi.LIGHT.stride, abi.MATERIAL.stride, abi.MATERIAL.used,
                                *range(len(abi.LIGHT_KINDS)), 1]


def test_every_declared_kernel_has_the_declared_parameters(renderer):
    built = {}
    for source in ("shade_pixels.cl", "shade_vertices.cl", "outline.cl", "resolve.cl"):
        text = (programs.kernel_dir() / source).read_text()
        built.update(renderer.programs.build(source, text, ("-cl-kernel-arg-info", "-DVW=1")))
    assert set(abi.KERNELS) <= set(built)
    for name, params in abi.KERNELS.items():
        kernel = built[name]
        assert kernel.num_args == len(params), name
        got = [kernel.get_arg_info(i, cl.kernel_arg_info.NAME) for i in range(kernel.num_args)]
        assert got == [p.name for p in params], name


def test_arguments_go_by_name_with_a_clear_error():
    args = {a.name: i for i, a in enumerate(abi.KERNELS["flat_resolve"])}
    assert abi.ordered("flat_resolve", args) == list(range(len(args)))
    with pytest.raises(TypeError, match=r"flat_resolve: missing arguments \['color'\]"):
        abi.ordered("flat_resolve", {k: v for k, v in args.items() if k != "color"})
    with pytest.raises(TypeError, match=r"unknown arguments \['colour'\]"):
        abi.ordered("flat_resolve", dict(args, colour=0))


def test_scalar_types_follow_the_precision():
    floats = abi.scalar_dtypes("flat_resolve", np.float32)
    doubles = abi.scalar_dtypes("flat_resolve", np.float64)
    # n_pixels, face_id, face_color, bg_r .. bg_a, color
    assert floats[0] == doubles[0] == np.int32 and floats[1] is floats[2] is floats[7] is None
    assert floats[3:7] == [np.float32] * 4 and doubles[3:7] == [np.float64] * 4


def test_a_light_kind_is_decided_in_one_place():
    assert clshade.SpotLight((0, 1, 0), (0, -1, 0), 180).kind == "point"
    assert clshade.SpotLight((0, 1, 0), (0, -1, 0), 30).kind == "spot"
    assert clshade.PointLight((0, 1, 0, 0)).kind == "directional"
    assert clshade.PointLight((0, 1, 0)).kind == "point"
    assert {lt.kind for lt in (clshade.PointLight((0, 1, 0)),)} <= set(abi.LIGHT_KINDS)


def _record_of(light, view, fold_attenuation):
    """One light's record, field by field, as the layout defines it: the
    oracle pack_lights' column-wise filling must match bit for bit."""
    row = np.zeros(abi.LIGHT.stride)
    row[abi.LIGHT.slice("position")] = view @ np.asarray(light.position)
    row[abi.LIGHT.slice("attenuation")] = light.attenuation
    if light.kind == "spot":
        d = view[:3, :3] @ np.asarray(light.direction)
        row[abi.LIGHT.slice("direction")] = d / np.linalg.norm(d)
        row[abi.LIGHT["cos_cutoff"]] = light.cos_cutoff
        row[abi.LIGHT["exponent"]] = light.exponent
        row[abi.LIGHT["is_spot"]] = 1.0
    row[abi.LIGHT["range"]] = light.range or 0.0
    if light.range is not None:
        row[abi.LIGHT.slice("ambient")] = light.ambient[:3]
    scale = 1.0 / max(light.attenuation[0], abi.ATT_MIN_DENOM) if fold_attenuation and not light.directional \
        else 1.0
    row[abi.LIGHT.slice("diffuse")] = np.multiply(light.diffuse[:3], scale)
    row[abi.LIGHT.slice("specular")] = np.multiply(light.specular[:3], scale)
    return row


@pytest.mark.parametrize("fold_attenuation", [False, True])
def test_packed_lights_are_each_lights_record_bit_for_bit(fold_attenuation):
    rng = np.random.default_rng(11)
    lights = []
    for k in range(40):
        colours = dict(ambient=tuple(rng.random(3)), diffuse=tuple(rng.random(3)), specular=tuple(rng.random(3)))
        reach = float(rng.uniform(0.5, 9)) if k % 3 else None
        if k % 4 == 0:
            lights.append(clshade.PointLight(tuple(rng.uniform(-1, 1, 3)) + (0.0,), **colours))
        elif k % 4 == 1:
            lights.append(clshade.SpotLight(tuple(rng.uniform(-5, 5, 3)), tuple(rng.uniform(-1, 1, 3)),
                                            float(rng.uniform(5, 90)), float(rng.uniform(0, 8)), range=reach,
                                            attenuation=(float(rng.uniform(1e-300, 3)), 0, 0), **colours))
        else:
            lights.append(clshade.PointLight(tuple(rng.uniform(-5, 5, 3)), range=reach,
                                             attenuation=(float(rng.choice([1e-300, 0.5, 2.0])), 0, 0), **colours))
    view = np.array([[0.6, -0.8, 0.0, 1.5], [0.48, 0.36, -0.8, -2.0], [0.64, 0.48, 0.6, -7.25], [0, 0, 0, 1]])
    got = packing.pack_lights(lights, view, fold_attenuation)
    expected = np.array([_record_of(light, view, fold_attenuation) for light in lights])
    assert got.tobytes() == expected.tobytes()
    assert packing.pack_lights([], view).shape == (1, abi.LIGHT.stride)
