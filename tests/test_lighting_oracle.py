"""The lighting kernel against the float64 numpy reference on random points."""
import numpy as np
import pytest

import clshade
from clshade import reference

from conftest import DOUBLE_TOL, FAST_TOL, FLOAT_TOL


def random_setup(rng, n=4000):
    # Points in front of the camera, arbitrary normals (unnormalised on purpose).
    positions = rng.uniform(-3, 3, size=(n, 3)) - np.array([0, 0, 6])
    normals = rng.normal(size=(n, 3)) * rng.uniform(0.1, 5, size=(n, 1))
    material = clshade.Material(ambient=(0.1, 0.2, 0.3), diffuse=(0.7, 0.5, 0.3, 0.8),
                                specular=(0.9, 0.9, 0.6), shininess=25)
    lights = [
        clshade.PointLight((1, 2, -2), ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6),
                           specular=(0.5, 0.5, 0.5), attenuation=(1, 0.05, 0.02)),
        clshade.PointLight((0.3, 1, 0.5, 0), diffuse=(0.3, 0.2, 0.1), specular=(0.2, 0.2, 0.2)),
        clshade.SpotLight((0, 3, -4), direction=(0, -1, -0.3), cutoff=40, exponent=3,
                          diffuse=(0.5, 0.5, 0.7), specular=(0.3, 0.3, 0.3)),
    ]
    return positions, normals, material, lights


@pytest.mark.parametrize("precision,tol", [("float", FLOAT_TOL), ("fast", FAST_TOL), ("double", DOUBLE_TOL)])
@pytest.mark.parametrize("specular", ["blinn", "phong"])
@pytest.mark.parametrize("toon", [None, True])
def test_kernel_matches_reference(renderer, rng, precision, tol, specular, toon):
    p, n, m, lights = random_setup(rng)
    got = renderer.shade_points(p, n, m, lights, specular=specular, toon=toon, precision=precision)
    want = reference.shade_points(p, n, m, lights, specular=specular, toon=toon)
    assert got.shape == (p.shape[0], 4)
    assert got.dtype == (np.float64 if precision == "double" else np.float32)
    assert np.all(np.isfinite(got))
    if toon:
        # A point whose L.N lies within rounding of a band edge may fall on
        # either side; exclude those (measured in float64) from the comparison.
        near_edge = np.zeros(p.shape[0], bool)
        for light in lights:
            pos = np.asarray(light.position)
            L = pos[:3] - p * pos[3]
            L /= np.linalg.norm(L, axis=1, keepdims=True)
            ndotl = np.sum(L * n / np.linalg.norm(n, axis=1, keepdims=True), axis=1)
            for edge in (0.0, 0.25, 0.5, 0.75):
                near_edge |= np.abs(ndotl - edge) < 1e-4
        got, want = got[~near_edge], want[~near_edge]
    np.testing.assert_allclose(got, want, atol=tol, rtol=0)


def test_output_alpha_is_material_diffuse_alpha(renderer, rng):
    p, n, m, lights = random_setup(rng, 50)
    got = renderer.shade_points(p, n, m, lights)
    np.testing.assert_array_equal(got[:, 3], np.float32(0.8))


def test_no_lights_gives_black_with_alpha(renderer):
    got = renderer.shade_points([[0, 0, -1]], [[0, 0, 1]], clshade.Material(), [])
    np.testing.assert_array_equal(got, [[0, 0, 0, 1]])


PRECISION_TOLS = [("float", FLOAT_TOL), ("fast", FAST_TOL), ("double", DOUBLE_TOL)]


@pytest.mark.parametrize("precision, tol", PRECISION_TOLS)
def test_normals_of_any_non_zero_length_light_as_their_direction(renderer, precision, tol):
    """The host makes shade_points' normals unit length whatever their size
    (1e-31 and 1e-40 too); the reference did so only above GEOM_EPS and read
    them as no normal (ambient only), 1.0 away from the kernels."""
    m = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(1, 1, 1, 1), specular=(0, 0, 0), shininess=10)
    lights = [clshade.PointLight((0, 0, 0))]
    p = np.array([[0.0, 0.0, -5.0]] * 4)
    n = np.array([[0, 0, 1e-31], [0, 0, 1e-40], [0, 0, 1.0], [0, 0, 0]])
    want = reference.shade_points(p, n, m, lights)
    assert np.allclose(want[:3, :3], want[2, :3]) and want[0, 0] > 1.0 and want[3, 0] < 0.1
    for specialize in (True, False):
        got = renderer.shade_points(p, n, m, lights, precision=precision, specialize=specialize)
        np.testing.assert_allclose(got, want, atol=tol, rtol=0)


@pytest.mark.parametrize("precision, tol", PRECISION_TOLS)
def test_powers_of_bases_below_1e_30_and_of_denormals(renderer, precision, tol):
    """x^y for 0 < x < 1e-30: the float kernels floored x at 1e-30 before the
    power, (1e-35)^0.01 coming out 0.50 against 0.45; bases below float32's
    normal range (denormals) need the scaled logarithm.  (Not below about 1e-42:
    float32 holds such a cosine to a few bits only, an input error the power
    passes on, not the kernel's.)"""
    m = clshade.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1, 1), specular=(0, 0, 0), shininess=1)
    p = np.array([[0.0, 0.0, -5.0]])
    n = np.array([[1.0, 0.0, 0.0]])
    for cos_phi in (1e-35, 1e-40, 3e-30, 0.5):
        for exponent in (0.01, 0.5):
            spot = clshade.SpotLight((1, 0, -5), (-cos_phi, 1, 0), 90, exponent, ambient=(0, 0, 0))
            want = reference.shade_points(p, n, m, [spot])
            got = renderer.shade_points(p, n, m, [spot], precision=precision)
            np.testing.assert_allclose(got, want, atol=tol, rtol=0, err_msg=f"cos_phi {cos_phi}, exponent {exponent}")


#: The float builds' error near a highlight, relative to max(1, |colour|), per unit of shininess:
#: N.H (or R.E) rounded to float32 carries a relative error of a few 1e-8 (R.E, made of more
#: roundings, several 1e-7), which x^shininess multiplies by shininess (its condition number).
#: Measured on this scene: Blinn 0.9e-7 (fast 2e-7), Phong 3.6e-7 (fast 7.7e-7) per unit of
#: shininess.  docs/design.md, section 3.
HIGHLIGHT_TOL_PER_SHININESS = 1e-6


@pytest.mark.parametrize("specular", ["blinn", "phong"])
@pytest.mark.parametrize("precision, tol", [("float", FLOAT_TOL), ("fast", FAST_TOL)])
def test_float_error_near_a_highlight_stays_within_its_conditioning(renderer, specular, precision, tol):
    """Around a highlight of shininess s the float result is within
    max(tol, s * 1e-6) of the float64 reference (the bound the contract
    states), and the double build within 1e-9 whatever s."""
    theta = np.linspace(-0.08, 0.08, 161)
    n = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    p = np.tile([[0.0, 0.0, -5.0]], (theta.size, 1))
    lights = [clshade.PointLight((0, 0, 0), ambient=(0, 0, 0))]
    for shininess in (32.0, 128.0, 1e3, 1e4):
        m = clshade.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0, 1), specular=(1, 1, 1), shininess=shininess)
        want = reference.shade_points(p, n, m, lights, specular=specular)
        got = renderer.shade_points(p, n, m, lights, specular=specular, precision=precision).astype(np.float64)
        bound = max(tol, shininess * HIGHLIGHT_TOL_PER_SHININESS)
        assert np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))) <= bound, shininess
        dbl = renderer.shade_points(p, n, m, lights, specular=specular, precision="double")
        assert np.max(np.abs(dbl - want)) <= DOUBLE_TOL
