"""Diffuse-only lighting (kernels/lighting.h, CLSHADE_COSINE_ONLY): a float
kernel specialised for a scene without specular light computes cos(N, L)
from N and L scaled by powers of two, without their unit vectors.  These
tests hold it to what the unit-vector path gives (the uber kernel, which
keeps it) and to the float64 reference, on the hard-case catalogue with its
specular taken away and on random points, lights and magnitudes, and show
which builds take that path.

Tolerances: FLOAT_TOL (1e-5, relative to max(1, |value|)) against the
reference, as every float build; 1e-6 against the uber kernel, as
tests/test_plan.py holds every specialised kernel to it."""
import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import clshade
from clshade import reference
from clshade.hardcases import CASES
from clshade.target import Target

from conftest import FLOAT_TOL, simple_scene

UBER_TOL = 1e-6
EXPECT = ("CLSHADE_EXPECT_COSINE_ONLY",)


def _matte(material: clshade.Material) -> clshade.Material:
    return dataclasses.replace(material, specular=(0.0, 0.0, 0.0, material.specular[3]))


@pytest.fixture(scope="module")
def expecting(renderer):
    """A renderer whose kernels are built with CLSHADE_EXPECT_COSINE_ONLY:
    every build it makes stops unless the diffuse-only path is compiled in."""
    return clshade.Renderer(renderer.device, target=Target.for_device(renderer.device).replace(defines=EXPECT))


def _compare(expecting, renderer, p, n, material, lights, toon=None):
    """The diffuse-only kernel's colours at points p with normals n, checked
    to be finite and within UBER_TOL of the uber kernel's (unit vectors)."""
    got = expecting.shade_points(p, n, material, lights, toon=toon).astype(np.float64)
    uber = renderer.shade_points(p, n, material, lights, toon=toon, specialize=False).astype(np.float64)
    assert np.all(np.isfinite(got)), got
    scale = np.maximum(1.0, np.abs(uber))
    assert np.all(np.abs(got - uber) <= UBER_TOL * scale), np.max(np.abs(got - uber) / scale)
    return got


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_catalogue_case_without_specular(renderer, expecting, case):
    """Every hard case (zero, denormal and tiny normals, the light at the
    point, at the eye, grazing light, cones, huge and tiny attenuation,
    coordinates of 1e7), its material's specular taken away: the diffuse-only
    kernel against the uber kernel and the float64 reference."""
    p, n = case.arrays()
    material = _matte(case.material)
    got = _compare(expecting, renderer, p, n, material, case.lights)
    want = reference.shade_points(p, n, material, case.lights)
    assert np.all(np.abs(got - want) <= FLOAT_TOL * np.maximum(1.0, np.abs(want))), (got, want)


@pytest.mark.parametrize("case", [c for c in CASES if "grazing" in c.name or "light at" in c.name],
                         ids=lambda c: c.name)
def test_toon_bands_without_specular(renderer, expecting, case):
    """Toon shading quantises the same cosine: the bands agree with the uber kernel's."""
    p, n = case.arrays()
    _compare(expecting, renderer, p, n, _matte(case.material), case.lights, toon=True)


# magnitudes across the whole float range a frame allows (validate.MAX_COORDINATE = 1e18)
magnitude = st.sampled_from([1e-20, 1e-6, 1e-3, 1.0, 7.0, 1e3, 1e6, 1e12, 1e17])
component = st.floats(-1, 1, allow_nan=False, width=32)
direction = st.tuples(component, component, component).filter(lambda v: max(map(abs, v)) > 1e-3)


@st.composite
def light(draw):
    kind = draw(st.sampled_from(["point", "directional", "spot"]))
    pos = tuple(draw(magnitude) * c for c in draw(direction))
    att = draw(st.sampled_from([(1, 0, 0), (1, 0.05, 0.01), (0, 1, 0), (0.5, 0, 1e-6)]))
    colour = dict(ambient=(0.1, 0.2, 0.1), diffuse=(0.9, 0.7, 0.5), specular=(1, 1, 1))
    if kind == "directional":
        return clshade.PointLight((*pos, 0.0), **colour)
    rng = draw(st.one_of(st.none(), st.sampled_from([0.5, 10.0, 1e6])))
    if kind == "point":
        return clshade.PointLight(pos, attenuation=att, range=rng, **colour)
    return clshade.SpotLight(pos, draw(direction), draw(st.sampled_from([10.0, 60.0, 90.0, 180.0])),
                             draw(st.sampled_from([0.0, 2.0, 40.0])), attenuation=att, range=rng, **colour)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(points=st.lists(st.tuples(magnitude, direction, direction), min_size=1, max_size=16),
       lights=st.lists(light(), min_size=1, max_size=3))
def test_random_points_and_magnitudes(renderer, expecting, points, lights):
    """Random points at every magnitude, unit normals in every direction and
    point, directional and spot lights at every magnitude (with and without
    attenuation and range): the same colours as the uber kernel, finite."""
    p = np.array([[m * c for c in d] for m, d, _ in points])
    n = np.array([nd for _, _, nd in points], float)
    assume(np.all(np.max(np.abs(n), axis=1) > 0))
    material = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.5, 0.4), specular=(0, 0, 0))
    _compare(expecting, renderer, p, n, material, lights)


@pytest.mark.parametrize("shading", ["phong", "toon", "gouraud", "flat"])
def test_diffuse_frames_take_the_cosine_path(renderer, expecting, shading):
    """A diffuse-only frame, in every shading mode, builds the diffuse-only
    path (the expecting renderer would stop otherwise) and gives the uber
    kernel's image."""
    scene = simple_scene(material=clshade.Material(diffuse=(0.7, 0.5, 0.3), specular=(0, 0, 0)))
    got = expecting.render(scene, 48, 40, shading=shading)
    assert "NO_SPECULAR" in got.plan.defines
    uber = renderer.render(scene, 48, 40, shading=shading, specialize=False)
    assert np.max(np.abs(got.color - uber.color)) <= UBER_TOL


@pytest.mark.parametrize("why, kwargs", [
    ("specular light", dict()),
    ("double precision", dict(precision="double")),
])
def test_builds_with_unit_vectors_are_refused_by_the_check(expecting, why, kwargs):
    """The check the tests above rely on can fail: a build that keeps the unit
    vectors (specular light to reflect, or double precision) stops, with a
    KernelBuildError naming it."""
    material = clshade.Material(specular=(0.5, 0.5, 0.5)) if why == "specular light" else \
        clshade.Material(specular=(0, 0, 0))
    scene = simple_scene(material=material)
    with pytest.raises(clshade.KernelBuildError, match="CLSHADE_EXPECT_COSINE_ONLY"):
        expecting.render(scene, 32, 24, **kwargs)
