"""Analytic cases of each lighting term (PyTorch3D style): known angles give
known values, computed here by hand, not by the code under test."""
import math

import numpy as np
import pytest

import clshade

WHITE = (1.0, 1.0, 1.0, 1.0)
BLACK = (0.0, 0.0, 0.0, 1.0)
DIFFUSE_ONLY = clshade.Material(ambient=BLACK, diffuse=WHITE, specular=BLACK, shininess=1)
SPECULAR_ONLY = clshade.Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=1)
P = [[0.0, 0.0, -5.0]]          # a point in front of the eye
N_UP = [[0.0, 0.0, 1.0]]        # facing the eye


def light_dir(theta_deg, **kw):
    """Directional light at angle theta from the normal (0, 0, 1), in the xz plane."""
    t = math.radians(theta_deg)
    return clshade.PointLight((math.sin(t), 0.0, math.cos(t), 0.0), ambient=BLACK, **kw)


@pytest.mark.parametrize("theta,expected", [(0, 1.0), (45, 1 / math.sqrt(2)), (60, 0.5), (90, 0.0), (120, 0.0)])
def test_diffuse_cosine_law(renderer, theta, expected):
    got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [light_dir(theta)])
    np.testing.assert_allclose(got[0, :3], expected, atol=1e-6)


def test_ambient_is_product_and_unlit_by_angle(renderer):
    m = clshade.Material(ambient=(0.5, 0.25, 1.0), diffuse=BLACK, specular=BLACK)
    light = clshade.PointLight((0, 0, 1, 0), ambient=(0.4, 0.4, 0.2))
    got = renderer.shade_points(P + P, N_UP + [[0, 0, -1]], m, [light])
    np.testing.assert_allclose(got[:, :3], [[0.2, 0.1, 0.2]] * 2, atol=1e-7)


def test_specular_blinn_half_vector(renderer):
    # Light at 60 degrees from N, eye along N: H is at 30 degrees, N.H = cos 30.
    m = clshade.Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=8)
    got = renderer.shade_points(P, N_UP, m, [light_dir(60)], specular="blinn")
    np.testing.assert_allclose(got[0, :3], math.cos(math.radians(30)) ** 8, atol=1e-6)


def test_specular_phong_reflect_vector(renderer):
    # Light at 30 degrees from N: R is mirrored to -30 degrees, the eye along N,
    # so R.E = cos 30 (Blinn would give N.H = cos 15).
    m = clshade.Material(ambient=BLACK, diffuse=BLACK, specular=WHITE, shininess=8)
    got = renderer.shade_points(P, N_UP, m, [light_dir(30)], specular="phong")
    np.testing.assert_allclose(got[0, :3], math.cos(math.radians(30)) ** 8, atol=1e-6)
    blinn = renderer.shade_points(P, N_UP, m, [light_dir(30)], specular="blinn")
    np.testing.assert_allclose(blinn[0, :3], math.cos(math.radians(15)) ** 8, atol=1e-6)


@pytest.mark.parametrize("specular", ["blinn", "phong"])
def test_light_behind_surface_gives_no_specular(renderer, specular):
    # L.N < 0 although N.H > 0 for Blinn (light grazing from behind, eye in front).
    got = renderer.shade_points(P, N_UP, SPECULAR_ONLY, [light_dir(100)], specular=specular)
    np.testing.assert_array_equal(got[0, :3], 0.0)


def test_directional_vs_point_by_w(renderer):
    # A point light straight above the point vs a directional light along +z.
    point = clshade.PointLight((0, 0, -4, 1), ambient=BLACK)
    directional = clshade.PointLight((0, 0, 1, 0), ambient=BLACK)
    pts = [[0, 0, -5], [0.5, 0, -5]]
    nrm = [[0, 0, 1], [0, 0, 1]]
    got_p = renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [point])
    got_d = renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [directional])
    np.testing.assert_allclose(got_d[:, 0], [1.0, 1.0], atol=1e-6)       # same direction everywhere
    np.testing.assert_allclose(got_p[:, 0], [1.0, 1 / math.sqrt(1.25)], atol=1e-6)  # cos of the angle to (0,0,-4)


def test_homogeneous_point_is_divided_by_w(renderer):
    a = clshade.PointLight((0, 0, -4, 1), ambient=BLACK)
    b = clshade.PointLight((0, 0, -8, 2), ambient=BLACK)
    pts, nrm = [[0.5, 0, -5]], [[0, 0, 1]]
    np.testing.assert_array_equal(renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [a]),
                                  renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [b]))


def spot(cutoff, exponent=0.0):
    # Spotlight 1 unit above the surface point (0, 0, -5), pointing down -z.
    return clshade.SpotLight((0, 0, -4), direction=(0, 0, -1), cutoff=cutoff, exponent=exponent, ambient=BLACK)


def point_at_angle(phi_deg):
    """Surface point on the plane z = -5 seen from the spot at angle phi off its axis."""
    return [[math.tan(math.radians(phi_deg)), 0.0, -5.0]]


def test_spot_inside_and_outside(renderer):
    inside = renderer.shade_points(point_at_angle(20), N_UP, DIFFUSE_ONLY, [spot(30)])
    outside = renderer.shade_points(point_at_angle(40), N_UP, DIFFUSE_ONLY, [spot(30)])
    np.testing.assert_allclose(inside[0, 0], math.cos(math.radians(20)), atol=1e-6)
    np.testing.assert_array_equal(outside[0, :3], 0.0)


def test_spot_exactly_at_cutoff_is_inside(renderer):
    # 45 degrees: the point (1, 0, -5) seen from (0, 0, -4) is exactly on a 45 degree cone.
    got = renderer.shade_points([[1.0, 0.0, -5.0]], N_UP, DIFFUSE_ONLY, [spot(45)])
    np.testing.assert_allclose(got[0, 0], math.cos(math.radians(45)), atol=1e-6)


@pytest.mark.parametrize("alpha", [1, 4, 30])
def test_spot_cos_alpha_falloff(renderer, alpha):
    phi = 25
    got = renderer.shade_points(point_at_angle(phi), N_UP, DIFFUSE_ONLY, [spot(60, alpha)])
    c = math.cos(math.radians(phi))
    np.testing.assert_allclose(got[0, 0], c ** alpha * c, rtol=1e-5)   # spot * (L.N = cos phi)


def test_cutoff_180_is_a_point_light(renderer):
    point = clshade.PointLight((0, 0, -4), ambient=BLACK)
    pts = [[3, 0, -5], [0, 2, -5]]
    nrm = [[0, 0, 1], [0.3, 0, 1]]
    np.testing.assert_array_equal(renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [spot(180, exponent=5)]),
                                  renderer.shade_points(pts, nrm, DIFFUSE_ONLY, [point]))


@pytest.mark.parametrize("att,d", [((1, 0, 0), 2.0), ((0, 1, 0), 2.0), ((0, 0, 1), 2.0), ((1, 0.5, 0.25), 3.0)])
def test_distance_attenuation(renderer, att, d):
    light = clshade.PointLight((0, 0, -5 + d), ambient=BLACK, attenuation=att)
    got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [light])
    np.testing.assert_allclose(got[0, 0], 1.0 / (att[0] + att[1] * d + att[2] * d * d), rtol=1e-6)


def test_attenuation_ignored_for_directional(renderer):
    light = clshade.PointLight((0, 0, 1, 0), ambient=BLACK, attenuation=(0, 0, 5))
    np.testing.assert_allclose(renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [light])[0, 0], 1.0, atol=1e-7)


def test_lights_add_up(renderer):
    a = light_dir(0, diffuse=(0.25, 0.25, 0.25))
    b = light_dir(60, diffuse=(0.5, 0.5, 0.5))
    got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [a, b])
    np.testing.assert_allclose(got[0, 0], 0.25 + 0.5 * 0.5, atol=1e-6)


# The lecture's toon table: L.N in [0.75, 1] -> 0.75, [0.5, 0.75) -> 0.5, [0.25, 0.5) -> 0.25, [0, 0.25) -> 0.
@pytest.mark.parametrize("cos_theta,band", [(1.0, 0.75), (0.8, 0.75), (0.75, 0.75), (0.7, 0.5), (0.5, 0.5),
                                            (0.3, 0.25), (0.25, 0.25), (0.2, 0.0), (0.0, 0.0), (-0.5, 0.0)])
def test_toon_lecture_table(renderer, cos_theta, band):
    theta = math.degrees(math.acos(cos_theta))
    got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [light_dir(theta)], toon=True)
    # acos/cos round-trips may land a hair below a band edge; nudge the light by the
    # exact cosine instead when the value is a band edge.
    if cos_theta in (0.75, 0.5, 0.25, 0.0, 1.0):
        direction = (math.sqrt(max(0.0, 1 - cos_theta ** 2)), 0.0, cos_theta, 0.0)
        got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY,
                                    [clshade.PointLight(direction, ambient=BLACK)], toon=True)
    assert got[0, 0] == pytest.approx(band, abs=1e-7)


def test_toon_custom_bands(renderer):
    got = renderer.shade_points(P, N_UP, DIFFUSE_ONLY, [light_dir(60)], toon=(0.9, 0.4))
    assert got[0, 0] == pytest.approx(0.4)


@pytest.mark.parametrize("side", ["kernel", "reference"])
def test_viewer_at_infinity_and_local_viewer(renderer, side):
    # The point (3, 0, -5) facing +z under a directional light along +z (L = N).
    # Viewer at infinity (orthographic cameras): E = (0, 0, 1) = N, so H = N
    # and the specular is full.  Local viewer (perspective): E = (-3, 0, 5) /
    # sqrt 34, at atan(3/5) from N, so H is at half that angle.
    from clshade import reference
    m = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0.5, 0.5, 0.5), shininess=20)
    light = clshade.PointLight((0, 0, 1, 0), ambient=(0.2, 0.2, 0.2))
    shade = renderer.shade_points if side == "kernel" else reference.shade_points
    far = shade([[3, 0, -5]], N_UP, m, [light], viewer="infinite")
    near = shade([[3, 0, -5]], N_UP, m, [light], viewer="local")
    np.testing.assert_allclose(far[0, :3], 0.02 + 0.6 + 0.5, atol=1e-6)
    np.testing.assert_allclose(near[0, :3], 0.02 + 0.6 + 0.5 * math.cos(math.atan(3 / 5) / 2) ** 20, atol=1e-6)
    with pytest.raises(clshade.ValidationError, match="viewer"):
        shade([[3, 0, -5]], N_UP, m, [light], viewer="orthographic")
