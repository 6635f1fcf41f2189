"""The target description (clshade.target): chosen from the device,
overridable, and the kernels' two paths (PoCL 3.0's and the portable one)
agreeing within the float contract on the PoCL device."""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import clshade
from clshade import icd, reference
from clshade.device import find_device, is_simulator
from clshade.target import Target, pocl_avx512_mismatch, runtime

from conftest import DOUBLE_TOL, FAST_TOL, FLOAT_TOL, simple_scene


def _renderer_or_skip(device, target):
    """A Renderer of target, or a skip where the device is known not to build it
    (Target.build_problem: PoCL's 16-point kernels on some AVX-512 CPUs)."""
    problem = target.build_problem(device)
    if problem:
        pytest.skip(problem)
    return clshade.Renderer(device, target=target)


def _scene():
    lights = [clshade.PointLight((2, 3, 4), attenuation=(1, 0.05, 0.01)),
              clshade.SpotLight((0, 3, 1), direction=(0, -1, -0.3), cutoff=35, exponent=4, ambient=(0, 0, 0)),
              clshade.PointLight((-1, 0.5, 0.5, 0), diffuse=(0.2, 0.2, 0.3))]
    return simple_scene(material=clshade.Material(specular=(0.8, 0.8, 0.8), shininess=37), lights=lights)


def test_pocl_cpu_gets_the_pocl_path_as_wide_as_its_vectors_and_zero_copy(renderer):
    if runtime(renderer.device) != "pocl" or not renderer.device.type & cl.device_type.CPU:
        pytest.skip("the suite's device is not PoCL's CPU device")
    t = renderer.target
    wide = 16 if renderer.device.native_vector_width_float >= 8 else 8      # AVX2 and AVX-512: float16 (measured)
    assert (t.portable, t.points_per_item, t.zero_copy, t.pow, t.work_group) == (False, wide, True, "poly", 64)
    assert t.stream_stores is True                            # measured: docs/devices.md
    assert t == Target.for_device(renderer.device)
    assert renderer.vector_width(1 << 20, "float") == wide
    assert renderer.vector_width(7, "float") == 1            # fewer points than a work-item's
    assert renderer.vector_width(1 << 20, "double") == 1
    assert renderer.vector_width(1 << 20, "float", row=20) == 1   # rows would split a work-item's pixels


def test_options_name_the_paths_and_defines():
    assert Target(portable=False).options() == ()
    assert Target(portable=True, pow="powr", defines=("A", "B=2")).options() == (
        "-DCLSHADE_PORTABLE", "-DCLSHADE_POWR", "-DA", "-DB=2")
    assert Target(portable=False, stream_stores=True).options() == ("-DCLSHADE_STREAM_STORES",)


@pytest.mark.parametrize("changes, field", [
    ({"points_per_item": 2}, "points_per_item"), ({"points_per_item": 32}, "points_per_item"),
    ({"pow": "native"}, "pow"), ({"zero_copy": 1}, "zero_copy"), ({"stream_stores": "yes"}, "stream_stores"),
    ({"work_group": 48}, "work_group"), ({"work_group": True}, "work_group"), ({"defines": ["X"]}, "defines"),
    ({"defines": ("-DX",)}, "defines")])
def test_bad_fields_are_refused_by_name(changes, field):
    with pytest.raises(clshade.ValidationError, match=f"target.{field}"):
        Target(**changes)


class _FakeDevice:
    """What Target.build_problem reads of a device."""
    def __init__(self, platform, cpu="znver3", device_type=cl.device_type.CPU):
        self.platform = type("Platform", (), {"name": platform})()
        self.type = device_type
        self.version = f"OpenCL 3.0 PoCL HSTR: pthread-x86_64-unknown-linux-gnu-{cpu}"


@pytest.mark.parametrize("avx512", [False, True])
def test_targets_pocl_cannot_build_on_some_avx512_cpus_are_named(monkeypatch, avx512):
    from clshade import target as target_module
    monkeypatch.setattr(target_module, "_AVX512", avx512)
    mismatch = _FakeDevice("Portable Computing Language", "znver3")         # an AVX-512 Zen 4, as LLVM 14 sees it
    known = _FakeDevice("Portable Computing Language", "sapphirerapids")    # compiled for with AVX-512
    intel = _FakeDevice("Intel(R) OpenCL")
    base = Target(points_per_item=8, portable=False, pow="poly")
    for width in (1, 4, 8, 16):
        for portable in (False, True):
            for pow_ in ("poly", "powr"):
                for fp64 in (False, True):
                    t = base.replace(points_per_item=width, portable=portable, pow=pow_, fp64=fp64)
                    problem = t.build_problem(mismatch)
                    # what breaks there (docs/devices.md): the portable path at 16 points (the compiler
                    # aborts) and in double precision (wrong frames), powr at 16 points (never finishes)
                    aborts = portable and width == 16
                    wrong_double = portable and fp64
                    hangs = not portable and pow_ == "powr" and width == 16
                    assert (problem is not None) == (avx512 and (aborts or wrong_double or hangs)), \
                        (width, portable, pow_, fp64)
                    if problem:
                        assert "AVX-512" in problem
                        assert ("portable=True with points_per_item=16" in problem) == aborts
                        assert ("portable=True with fp64=True" in problem) == wrong_double
                        assert ("pow='powr'" in problem) == hangs
                    assert t.build_problem(known) is None and t.build_problem(intel) is None


def test_a_build_that_makes_no_kernels_is_a_kernel_build_error(renderer, monkeypatch):
    # PoCL 3.0 on an AVX-512 CPU once answered a program from its cache with a good
    # build and no kernels; the frame then failed with KeyError: 'shade_barycentrics'
    monkeypatch.setattr(cl.Program, "all_kernels", lambda self: [])
    r = clshade.Renderer(renderer.device)
    with pytest.raises(clshade.KernelBuildError, match="made none of its kernels"):
        r.render(_scene(), 16, 16)


def test_renderer_takes_a_target_and_the_shorthands_override_it(renderer):
    t = Target.for_device(renderer.device).replace(points_per_item=1, zero_copy=False)
    r = clshade.Renderer(renderer.device, target=t)
    assert r.target is t and r.memory.zero_copy is False and r.vector_width(1 << 20, "float") == 1
    assert r.programs.target is t
    r2 = clshade.Renderer(renderer.device, target=t.replace(points_per_item=8), vector_width=1, zero_copy=True)
    assert r2.target.points_per_item == 1 and r2.target.zero_copy is True
    with pytest.raises(clshade.ValidationError, match="target"):
        clshade.Renderer(renderer.device, target={"portable": True})


@pytest.mark.parametrize("precision", clshade.PRECISIONS)
@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_portable_and_pocl_paths_agree_within_the_contract(renderer, shading, precision):
    """The same frames from the PoCL 3.0 path (clang builtins, element loads),
    the portable path (OpenCL's sqrt, fabs, vload/vstore) and the portable
    path with OpenCL's powr, against each other and the float64 reference.
    On PoCL's CPU device of an AVX-512 CPU it compiles for as one without
    AVX-512 (pocl_avx512_mismatch) the paths are compared at the widths the
    portable path builds at there, 1 and 8 points per work-item, with
    fp64=False; its 16-point and fp64 targets are refused before anything
    is built, and its double frames are a PrecisionError (Target.build_problem)."""
    scene = _scene()
    base = Target.for_device(renderer.device)
    tol = {"float": FLOAT_TOL, "fast": FAST_TOL, "double": DOUBLE_TOL}[precision]
    want, _ = reference.render(scene, 48, 32, shading=shading)
    if pocl_avx512_mismatch(renderer.device):
        for refused, why in ((base.replace(portable=True), "portable=True with points_per_item=16"),
                             (base.replace(portable=True, points_per_item=8), "portable=True with fp64=True")):
            with pytest.raises(clshade.ValidationError, match=why):
                clshade.Renderer(renderer.device, target=refused)
        setups = [(1, False), (8, False)]
    else:
        setups = [(base.points_per_item, base.fp64)]
    compared = 0
    for width, fp64 in setups:
        targets = {"pocl": base.replace(portable=False, points_per_item=width),
                   "portable": base.replace(portable=True, points_per_item=width, fp64=fp64),
                   "powr": base.replace(portable=True, pow="powr", points_per_item=width, fp64=fp64)}
        frames = {}
        for name, target in targets.items():
            r = clshade.Renderer(renderer.device, target=target)
            if precision == "double" and not target.fp64:
                with pytest.raises(clshade.PrecisionError):
                    r.render(scene, 48, 32, shading=shading, precision=precision)
                continue
            frames[name] = r.render(scene, 48, 32, shading=shading, precision=precision).color
            diff = np.abs(frames[name] - want)
            if shading == "toon":     # pixels on a band edge may round either way
                diff = np.sort(diff.reshape(-1))[: int(diff.size * 0.995)]
            assert diff.max() <= tol, (name, width)
        if "portable" not in frames:
            continue
        compared += 1
        if precision != "fast":
            # sqrt and fabs are IEEE either way, and the loads and stores move the same bits
            np.testing.assert_array_equal(frames["pocl"], frames["portable"], err_msg=f"{width} points")
        else:
            assert np.abs(frames["pocl"] - frames["portable"]).max() <= FAST_TOL, width
    # the paths were compared wherever the portable target allows the precision
    assert compared == sum(1 for _, fp64 in setups if fp64 or precision != "double")


def test_the_portable_path_renders_full_size_frames_on_pocl(renderer):
    """At 960x540 (thousands of work-items per group where the runtime picks
    the size) the portable path's 16-point kernels overflowed PoCL's worker
    stacks on an AVX2 CPU; with the target's work-groups both paths render
    the same frame, fresh and relit."""
    if runtime(renderer.device) != "pocl" or not renderer.device.type & cl.device_type.CPU:
        pytest.skip("the suite's device is not PoCL's CPU device")
    scene = _scene()
    portable = Target.for_device(renderer.device).replace(portable=True, points_per_item=16)
    if portable.build_problem(renderer.device):
        # an AVX-512 CPU, where PoCL's compiler aborts on these kernels: refused before any is built
        with pytest.raises(clshade.ValidationError, match="portable=True with points_per_item=16"):
            clshade.Renderer(renderer.device, target=portable)
        return
    frames = {}
    for name, target in {"pocl": Target.for_device(renderer.device), "portable": portable}.items():
        r = clshade.Renderer(renderer.device, target=target)
        fresh = r.render(scene, 960, 540)
        frames[name] = (fresh.color, r.render(scene, 960, 540, gbuffer=fresh.gbuffer).color)
    for a, b in zip(frames["pocl"], frames["portable"]):
        np.testing.assert_array_equal(a, b)


def _ranged_scene():
    """_scene() plus range-limited point lights: what tiled shading culls per tile."""
    sc = _scene()
    extra = [clshade.PointLight((x, 0.5, 1.0), diffuse=(0.3, 0.2, 0.1), range=1.5) for x in (-1.0, 0.0, 1.0)]
    return clshade.Scene(sc.objects, list(sc.lights) + extra, sc.camera, sc.background)


@pytest.mark.parametrize("width", [4, 8, 16])
@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_every_points_per_item_gives_the_scalar_frame(renderer, width, shading):
    """4, 8 and 16 points per work-item are the one model in wider vectors:
    the frames agree with scalar work-items within docs/design.md's 2e-6,
    tiled (rows of 64, a multiple of every width) and brute force alike, and
    are checked against the float64 reference as well."""
    base = Target.for_device(renderer.device)
    wide = _renderer_or_skip(renderer.device, base.replace(points_per_item=width))
    scalar = clshade.Renderer(renderer.device, target=base.replace(points_per_item=1))
    assert wide.vector_width(64 * 40, "float", row=64) == width
    for scene, tiled in ((_scene(), False), (_ranged_scene(), True)):
        if tiled and shading not in ("phong", "toon"):
            continue
        got = wide.render(scene, 64, 40, shading=shading, tiled=tiled).color
        want = scalar.render(scene, 64, 40, shading=shading, tiled=tiled).color
        assert np.abs(got - want).max() <= 2e-6, (width, tiled)
    ref, _ = reference.render(_scene(), 64, 40, shading=shading)
    diff = np.abs(wide.render(_scene(), 64, 40, shading=shading).color - ref)
    if shading == "toon":     # pixels on a band edge may round either way
        diff = np.sort(diff.reshape(-1))[: int(diff.size * 0.995)]
    assert diff.max() <= FLOAT_TOL


@pytest.mark.parametrize("relit", [False, True])
def test_scalar_work_items_past_the_last_pixel_leave_every_pixel_shaded(renderer, relit):
    """With 1 point per work-item the launch is whole work-groups (a multiple
    of 64 work-items), and those past the last pixel return without touching
    it: at 37x23 (851 pixels, 45 work-items past them) every pixel, the last
    included, is the float64 reference's, and the default target's frame
    within 2e-6; a fresh frame (shade_barycentrics) and a relit G-buffer
    (shade_pixels) alike."""
    scalar = clshade.Renderer(renderer.device,
                              target=Target.for_device(renderer.device).replace(points_per_item=1))
    scene = _scene()
    first = scalar.render(scene, 37, 23, shading="phong")
    got = scalar.render(scene, 37, 23, shading="phong", gbuffer=first.gbuffer).color if relit else first.color
    ref, _ = reference.render(scene, 37, 23, shading="phong")
    assert np.abs(got - ref).max() <= FLOAT_TOL
    assert np.abs(got[-1, -1] - ref[-1, -1]).max() <= FLOAT_TOL        # the last pixel
    assert np.abs(got - renderer.render(scene, 37, 23, shading="phong").color).max() <= 2e-6


@pytest.mark.parametrize("n", [7, 8, 15, 16, 17, 31, 33])
def test_16_points_per_item_shades_every_point_count(renderer, n):
    """shade_points with a 16-wide target around its widths: fewer than 16
    points fall back to 8 or 1, the last work-item shifts back; every point
    against the float64 reference."""
    r = _renderer_or_skip(renderer.device, Target.for_device(renderer.device).replace(points_per_item=16))
    assert r.vector_width(n, "float") == (16 if n >= 16 else 8 if n >= 8 else 1)
    rng = np.random.default_rng(n)
    p = rng.normal(size=(n, 3)) - [0, 0, 3]
    nn = rng.normal(size=(n, 3))
    lights = [clshade.PointLight((2, 3, 4), attenuation=(1, 0.05, 0.01))]
    got = r.shade_points(p, nn, clshade.Material(shininess=40), lights)
    want = reference.shade_points(p, nn, clshade.Material(shininess=40), lights)
    np.testing.assert_allclose(got, want, atol=FLOAT_TOL)


def test_a_16_wide_target_falls_back_to_8_then_1(renderer):
    r = _renderer_or_skip(renderer.device, Target.for_device(renderer.device).replace(points_per_item=16))
    assert r.vector_width(1 << 20, "float") == 16
    assert r.vector_width(1 << 20, "float", row=40) == 8      # rows of 40 would split 16-point work-items
    assert r.vector_width(1 << 20, "float", row=20) == 1
    assert r.vector_width(12, "float") == 8
    assert r.vector_width(1 << 20, "double") == 1


def test_a_work_group_size_gives_the_same_frame(renderer):
    scene = _scene()
    t = Target.for_device(renderer.device)
    a = clshade.Renderer(renderer.device, target=t).render(scene, 40, 24).color
    b = clshade.Renderer(renderer.device, target=t.replace(work_group=16)).render(scene, 40, 24).color
    np.testing.assert_array_equal(a, b)


def test_the_default_device_is_never_a_simulator(monkeypatch):
    monkeypatch.delenv("CLSHADE_DEVICE", raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    assert not is_simulator(find_device())


def test_intel_registration_adds_the_library_once_and_can_be_turned_off(monkeypatch, tmp_path):
    lib = tmp_path / "libintelocl.so"
    lib.write_bytes(b"")
    monkeypatch.setattr(icd, "intel_cpu_library", lambda: lib)
    monkeypatch.setattr(icd, "_vendor_folders", lambda: [tmp_path / "vendors"])
    monkeypatch.setenv("OCL_ICD_FILENAMES", "/some/other/libfoo.so")
    monkeypatch.setenv(icd.SWITCH, "0")
    assert icd.register_intel_cpu() is None
    monkeypatch.delenv(icd.SWITCH)
    assert icd.register_intel_cpu() == lib
    assert icd.register_intel_cpu() is None            # already listed
    import os
    assert os.environ["OCL_ICD_FILENAMES"] == f"/some/other/libfoo.so:{lib}"


def test_intel_registration_leaves_a_runtime_the_loader_finds_alone(monkeypatch, tmp_path):
    lib = tmp_path / "libintelocl.so"
    lib.write_bytes(b"")
    vendors = tmp_path / "vendors"
    vendors.mkdir()
    (vendors / "intel-cpu.icd").write_text(f"{lib}\n")
    monkeypatch.setattr(icd, "intel_cpu_library", lambda: lib)
    monkeypatch.setattr(icd, "_vendor_folders", lambda: [vendors])
    monkeypatch.delenv("OCL_ICD_FILENAMES", raising=False)
    assert icd.register_intel_cpu() is None
    # the placeholder path intel-opencl-rt ships does not count
    (vendors / "intel-cpu.icd").write_text("/opt/anaconda1anaconda2anaconda3/lib/libintelocl.so\n")
    assert icd.register_intel_cpu() == lib


def _intel_cpu():
    from clshade.device import all_devices
    return [d for d in all_devices() if runtime(d) == "intel-cpu"]


NO_INTEL = "Intel's CPU runtime is not installed (pip install clshade[intel])"


@pytest.mark.skipif(not _intel_cpu(), reason=NO_INTEL)
def test_intel_cpu_default_target_is_the_measured_one():
    """What a plain clshade.Renderer gets on Intel's CPU runtime: 16 points per
    work-item, the portable path, the polynomial pow, the runtime's work-group
    size, zero-copy (the choices docs/devices.md measured)."""
    dev = _intel_cpu()[0]
    t = Target.for_device(dev)
    assert (t.name, t.points_per_item, t.portable, t.pow, t.work_group, t.zero_copy) == (
        "intel-cpu", 16, True, "poly", None, True)
    r = clshade.Renderer(dev)
    assert r.target == t
    assert r.vector_width(1920 * 1080, "float", row=1920) == 16


@pytest.mark.skipif(not _intel_cpu(), reason=NO_INTEL)
@pytest.mark.parametrize("shading", clshade.SHADINGS)
@pytest.mark.parametrize("precision, tol", [("float", 1e-5), ("fast", FAST_TOL), ("double", 1e-12)])
def test_intel_cpu_gives_pocls_frames(renderer, shading, precision, tol):
    """The issue's contract across devices, with Intel's default (16-wide)
    target: float within 1e-5 of PoCL, double within 1e-12; tiled too."""
    if runtime(renderer.device) != "pocl":
        pytest.skip("the suite's device is not PoCL")
    intel = clshade.Renderer(_intel_cpu()[0])
    for scene, tiled in ((_scene(), False), (_ranged_scene(), True)):
        if tiled and shading not in ("phong", "toon"):
            continue
        want = renderer.render(scene, 64, 40, shading=shading, precision=precision, tiled=tiled).color
        got = intel.render(scene, 64, 40, shading=shading, precision=precision, tiled=tiled).color
        diff = np.abs(got.astype(np.float64) - want)
        if shading == "toon" and precision == "fast":   # a pixel on a band edge may round either way
            diff = np.sort(diff.reshape(-1))[: int(diff.size * 0.995)]
        assert diff.max() <= tol, tiled


@pytest.mark.parametrize("precision", clshade.PRECISIONS)
@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_streaming_image_stores_give_the_same_frames(renderer, shading, precision):
    """Target.stream_stores changes how the pixel kernels store the colour
    image, not what they store: the same frames bit for bit, fresh and relit,
    tiled and brute force, wide work-items and scalar ones (which keep plain
    stores, as 8-point ones do).  On clang-built devices the float frames'
    16-point kernels are built with CLSHADE_EXPECT_STREAMING, which stops the build
    unless the streaming stores are compiled in, so that this compares the
    two store paths and not one path with itself."""
    base = Target.for_device(renderer.device)
    clang = runtime(renderer.device) == "pocl"
    for width in (16, 8, 1):
        if base.replace(points_per_item=width).build_problem(renderer.device):
            continue                # PoCL's 16-point kernels on some AVX-512 CPUs (Target.build_problem)
        plain = clshade.Renderer(renderer.device, target=base.replace(points_per_item=width, stream_stores=False))
        expect = ("CLSHADE_EXPECT_STREAMING",) if clang and width >= 16 and precision != "double" else ()
        streaming = clshade.Renderer(renderer.device, target=base.replace(points_per_item=width, stream_stores=True,
                                                                          defines=expect))
        for scene, tiled in ((_scene(), False), (_ranged_scene(), True)):
            if tiled and shading not in ("phong", "toon"):
                continue
            want = plain.render(scene, 64, 40, shading=shading, precision=precision, tiled=tiled)
            got = streaming.render(scene, 64, 40, shading=shading, precision=precision, tiled=tiled)
            np.testing.assert_array_equal(got.color, want.color)
            relit = streaming.render(scene, 64, 40, shading=shading, precision=precision, tiled=tiled,
                                     gbuffer=got.gbuffer)
            np.testing.assert_array_equal(relit.color, want.color)


def test_expecting_streaming_stores_without_them_stops_the_build(renderer):
    """The check the test above relies on can fail: with plain stores, a build
    that expects streaming ones is refused (a KernelBuildError naming it)."""
    if runtime(renderer.device) != "pocl":
        pytest.skip("the check applies to clang-built kernels on PoCL")
    t = Target.for_device(renderer.device).replace(stream_stores=False, defines=("CLSHADE_EXPECT_STREAMING",))
    with pytest.raises(clshade.KernelBuildError, match="CLSHADE_EXPECT_STREAMING"):
        clshade.Renderer(renderer.device, target=t).render(_scene(), 64, 40)
