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
from clshade import reference, scenefile
from clshade.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]


def _limit_memory():
    import resource
    limit = 6 * 2 ** 30          # a fault that allocates without bound fails there, not on the machine
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def run_python(code: str, timeout: float = 300, **env_vars) -> subprocess.CompletedProcess:
    """code in a fresh interpreter with at most 6 GiB of address space (a
    crash or a runaway allocation there must not take the test run down),
    with env_vars added to its environment."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p),
               **env_vars)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(ROOT), preexec_fn=_limit_memory)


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


# -- items 5, 6: outputs written whole or not at all, never through links ---------------

SMALL_SCENE = """
[image]
width = 32
height = 24
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]
[[objects]]
mesh = "sphere"
args = { theta = 12, phi = 6 }
[[lights]]
type = "point"
position = [2, 3, 4]
"""


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SMALL_SCENE)
    return path


def _leftovers(folder: Path, keep: set) -> list:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


@pytest.fixture(scope="module")
def small_frame():
    sf = scenefile.loads(SMALL_SCENE)
    return clshade.Renderer().render(sf.scene, 16, 12)


@pytest.mark.parametrize("fault", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_a_failed_png_write_keeps_the_old_file_and_no_temporary(small_frame, tmp_path, monkeypatch, fault):
    from PIL import PngImagePlugin
    target = tmp_path / "existing.png"
    target.write_bytes(b"the old picture")
    real_save = PngImagePlugin._save

    def broken(im, fp, filename, *a, **k):      # half a PNG, then the disk is full (or Ctrl-C)
        fp.write(b"\x89PNG\r\n\x1a\n partial")
        raise fault
    monkeypatch.setattr(PngImagePlugin, "_save", broken)
    monkeypatch.setitem(PngImagePlugin.Image.SAVE, "PNG", broken)
    with pytest.raises(type(fault)):
        small_frame.save(target)
    assert target.read_bytes() == b"the old picture"
    assert _leftovers(tmp_path, {"existing.png"}) == []
    monkeypatch.setitem(PngImagePlugin.Image.SAVE, "PNG", real_save)
    small_frame.save(target)
    from PIL import Image
    assert Image.open(target).size == (16, 12)
    assert _leftovers(tmp_path, {"existing.png"}) == []


def test_a_new_file_gets_the_usual_permissions_and_an_old_one_keeps_its_own(small_frame, tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    small_frame.save(tmp_path / "new.png")
    assert (tmp_path / "new.png").stat().st_mode & 0o777 == 0o666 & ~umask
    (tmp_path / "old.png").write_bytes(b"x")
    os.chmod(tmp_path / "old.png", 0o640)
    small_frame.save(tmp_path / "old.png")
    assert (tmp_path / "old.png").stat().st_mode & 0o777 == 0o640


def test_a_failed_scene_save_keeps_the_old_file(tmp_path, monkeypatch):
    from clshade import atomicio
    sf = scenefile.loads(SMALL_SCENE)
    target = tmp_path / "copy.toml"
    target.write_text("# the old scene\n")

    def full_disk(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(atomicio.os, "fsync", full_disk)
    with pytest.raises(OSError):
        scenefile.save(sf, target)
    assert target.read_text() == "# the old scene\n"
    assert _leftovers(tmp_path, {"copy.toml"}) == []
    monkeypatch.undo()
    scenefile.save(sf, target)
    assert scenefile.dumps(scenefile.load(target), tmp_path) == scenefile.dumps(sf, tmp_path)


def test_sigterm_while_writing_keeps_the_old_png(scene_file, tmp_path):
    # the PNG writer is interrupted by SIGTERM half-way; before, the default
    # handler ended the process with a truncated file in place
    target = tmp_path / "existing.png"
    target.write_bytes(b"the old picture")
    r = run_python(f"""
        import os, signal, sys
        from PIL import Image, PngImagePlugin
        def killed(im, fp, filename, *a, **k):
            fp.write(b"\\x89PNG partial")
            fp.flush()
            os.kill(os.getpid(), signal.SIGTERM)
            fp.write(b"never")
        Image.SAVE["PNG"] = killed
        from clshade import cli
        sys.exit(cli.main(["render", {str(scene_file)!r}, "-o", {str(target)!r}]))
    """)
    assert r.returncode == 128 + 15, r.stderr[-2000:]
    assert target.read_bytes() == b"the old picture"
    assert _leftovers(tmp_path, {"existing.png", "scene.toml"}) == []


def test_frame_save_refuses_a_symlink(small_frame, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "out.png").symlink_to(victim)
    with pytest.raises(ValidationError, match="symbolic link"):
        small_frame.save(tmp_path / "out.png")
    assert victim.read_text() == "precious"
    (tmp_path / "dangling.png").symlink_to(tmp_path / "nowhere.png")
    with pytest.raises(ValidationError, match="symbolic link"):
        small_frame.save(tmp_path / "dangling.png")
    assert not (tmp_path / "nowhere.png").exists()


def test_compare_does_not_write_through_links_in_its_folder(scene_file, tmp_path, capsys):
    from clshade import cli
    out = tmp_path / "cmp"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "toon.png").symlink_to(victim)
    assert cli.main(["compare", str(scene_file), "-o", str(out), "--no-montage"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "toon.png" in err and "symbolic link" in err
    assert victim.read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["toon.png"]     # nothing written before the check


def test_render_refuses_a_symlinked_output(scene_file, tmp_path, capsys):
    from clshade import cli
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "out.png").symlink_to(victim)
    import signal
    before = signal.getsignal(signal.SIGTERM)
    assert cli.main(["render", str(scene_file), "-o", str(tmp_path / "out.png")]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert victim.read_text() == "precious"
    assert signal.getsignal(signal.SIGTERM) is before      # main's SIGTERM handler is its own business


def test_scene_save_refuses_a_symlink(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "s.toml").symlink_to(victim)
    with pytest.raises(ValidationError, match="symbolic link"):
        scenefile.save(scenefile.loads(SMALL_SCENE), tmp_path / "s.toml")
    assert victim.read_text() == "precious"


def test_a_fifo_is_refused_not_replaced(small_frame, tmp_path):
    fifo = tmp_path / "out.png"
    os.mkfifo(fifo)
    with pytest.raises(ValidationError, match="not a regular file"):
        small_frame.save(fifo)
    with pytest.raises(ValidationError, match="not a regular file"):
        scenefile.save(scenefile.loads(SMALL_SCENE), fifo)
    assert fifo.is_fifo()


def test_saves_from_many_threads_leave_the_umask_and_the_modes_as_they_were(tmp_path):
    """Reading the umask by setting it and setting it back, unguarded, lets two
    threads interleave the pair and leave the process's umask at 0."""
    import threading
    from clshade import atomicio
    old = os.umask(0o027)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)         # switch threads as often as the interpreter allows
    try:
        def work(t):
            for i in range(300):
                atomicio.write_bytes(tmp_path / f"t{t}_{i}.bin", b"x")
        threads = [threading.Thread(target=work, args=(t,)) for t in range(8)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert atomicio.current_umask() == 0o027
    finally:
        sys.setswitchinterval(interval)
        os.umask(old)
    modes = {p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert modes == {0o640}


# -- item 9: fast precision and an attenuation beyond float32 ---------------------------

def test_fast_refuses_an_attenuation_that_overflows_float32(renderer):
    light = [clshade.PointLight((0, 0, 1e5), attenuation=(1, 0, 1e30))]
    p, n = [[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]]
    got = renderer.shade_points(p, n, clshade.Material(), light, precision="float")
    np.testing.assert_allclose(got, reference.shade_points(p, n, clshade.Material(), light), atol=1e-6)
    with pytest.raises(ValidationError, match=r"lights\[0\]\.attenuation.*fast"):
        renderer.shade_points(p, n, clshade.Material(), light, precision="fast")


def test_fast_frames_are_never_nan(renderer):
    from conftest import simple_scene
    far = simple_scene(lights=[clshade.PointLight((0, 0, 1e5), attenuation=(1, 0, 1e30))])
    with pytest.raises(ValidationError, match=r"lights\[0\]\.attenuation"):
        renderer.render(far, 16, 12, precision="fast")
    for shading in ("flat", "phong"):
        frame = renderer.render(far, 16, 12, shading=shading, precision="float")
        assert np.all(np.isfinite(frame.color))
    # an attenuation float32 holds over the scene still renders fast
    near = simple_scene(lights=[clshade.PointLight((0, 0, 10), attenuation=(1, 0, 1e30))])
    assert np.all(np.isfinite(renderer.render(near, 16, 12, precision="fast").color))


def test_geometry_beyond_the_float_range_is_refused(renderer):
    from conftest import simple_scene
    from clshade import transforms
    scene = simple_scene(model=transforms.translation((0, 0, -1e20)))
    with pytest.raises(ValidationError, match=r"objects\[0\]: reaches"):
        renderer.render(scene, 8, 8)


# -- item 10: colours float32 cannot hold ------------------------------------------------

@pytest.mark.parametrize("make", [
    lambda: clshade.PointLight((1, 2, 3), diffuse=(1e39, 1, 1)),
    lambda: clshade.PointLight((1, 2, 3), ambient=(1e13, 1, 1)),
    lambda: clshade.SpotLight((1, 2, 3), (0, -1, 0), 30, specular=(1, 1e20, 1)),
    lambda: clshade.Material(diffuse=(1e300, 1, 1)),
    lambda: clshade.Material(ambient=(1, 1, 2e12)),
])
def test_colours_beyond_the_float_range_are_refused(make):
    with pytest.raises(ValidationError, match="<= 1e\\+12"):
        make()


def test_the_largest_colours_still_render_finite(renderer):
    big = clshade.Material(ambient=(1e12,) * 3, diffuse=(1e12,) * 3, specular=(1e12,) * 3, shininess=1)
    lights = [clshade.PointLight((0, 0, 0.5 * k), ambient=(1e12,) * 3, diffuse=(1e12,) * 3, specular=(1e12,) * 3,
                                 attenuation=(1e-30, 0, 1e-30)) for k in range(1, 5)]
    p, n = [[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]]
    for precision in ("float", "fast", "double"):
        out = renderer.shade_points(p, n, big, lights, precision=precision)
        assert np.all(np.isfinite(out)), precision


def test_interpolate_colors_refuses_colours_beyond_the_float_range(renderer):
    with pytest.raises(ValidationError, match="vertex_colors"):
        renderer.interpolate_colors([0], [[1, 0, 0]], [[0, 1, 2]], np.full((3, 4), 1e39))


# -- item 11: the length of a normal or direction does not matter ------------------------

@pytest.mark.parametrize("scale", [1e39, 1e300, 1e-30, 1e-300, 5e-324])
def test_shade_points_normal_length_does_not_matter(renderer, scale):
    p = [[0.0, 0.0, -1.0], [0.3, -0.2, -2.0]]
    n = np.array([[0.0, 0.0, 1.0], [0.2, 0.5, 0.8]])
    lights = [clshade.PointLight((2, 3, 4))]
    want = reference.shade_points(p, n, clshade.Material(), lights)
    for precision, tol in (("float", 1e-5), ("fast", 5e-5), ("double", 1e-9)):
        got = renderer.shade_points(p, n * scale if scale > 1e-320 else np.sign(n) * scale, clshade.Material(),
                                    lights, precision=precision)
        if scale > 1e-320:
            np.testing.assert_allclose(got, want, atol=tol, err_msg=precision)
        else:   # the smallest denormal: only the signs survive, still a direction
            np.testing.assert_allclose(got, reference.shade_points(p, np.sign(n), clshade.Material(), lights),
                                       atol=tol, err_msg=precision)


@pytest.mark.parametrize("scale", [1e300, 1e-300])
def test_mesh_normal_length_does_not_matter(scale):
    from clshade import shapes
    mesh = shapes.sphere(1.0, 12, 6)
    vn = mesh.vertex_normals
    fn = mesh.face_normals
    scaled = clshade.Mesh(mesh.vertices, mesh.faces, vertex_normals=vn * scale, face_normals=fn * scale)
    np.testing.assert_allclose(scaled.vertex_normals, vn, atol=1e-15)
    np.testing.assert_allclose(scaled.face_normals, fn, atol=1e-15)


@pytest.mark.parametrize("direction", [(0, 1e308, 1e308), (0, 1e-308, 1e-308), (0, 5e-324, 5e-324)])
def test_spot_direction_length_does_not_matter(direction):
    s = clshade.SpotLight((0, 0, 0), direction, 30)
    np.testing.assert_allclose(s.direction, (0, 2 ** -0.5, 2 ** -0.5), atol=1e-15)
    with pytest.raises(ValidationError, match="direction"):
        clshade.SpotLight((0, 0, 0), (0, 0, 0), 30)


# -- item 12: a G-buffer is relit only with what it was made from ------------------------

def test_a_gbuffer_refuses_another_camera_or_geometry(renderer):
    import pickle
    from conftest import simple_scene
    from clshade import shapes, transforms
    sphere = shapes.sphere(1.0, 16, 8)
    scene = simple_scene(mesh=clshade.Mesh(sphere.vertices, sphere.faces))
    first = renderer.render(scene, 24, 16)
    obj = scene.objects[0]
    relight = clshade.Scene(scene.objects, [clshade.PointLight((-2, 1, 3))], scene.camera)
    assert np.array_equal(renderer.render(relight, 24, 16, gbuffer=first.gbuffer).color,
                          renderer.render(relight, 24, 16).color)
    # an equal mesh made again (a scene file read twice) is the same geometry
    same = clshade.Mesh(obj.mesh.vertices.copy(), obj.mesh.faces.copy())
    again = clshade.Scene([clshade.Object(same, clshade.Material(diffuse=(0, 1, 0)), obj.model)], scene.lights,
                          scene.camera)
    renderer.render(again, 24, 16, gbuffer=first.gbuffer)
    cases = {
        "another camera": clshade.Scene(scene.objects, scene.lights,
                                        clshade.Camera.look_at((0, 1, 4), (0, 0, 0), (0, 1, 0))),
        "another mesh for objects\\[0\\]": clshade.Scene([clshade.Object(shapes.torus(), obj.material)],
                                                         scene.lights, scene.camera),
        "another model matrix for objects\\[0\\]": clshade.Scene(
            [clshade.Object(obj.mesh, obj.material, transforms.translation((0.1, 0, 0)))], scene.lights,
            scene.camera),
        "1 objects, this scene has 2": clshade.Scene([obj, clshade.Object(obj.mesh, obj.material)], scene.lights,
                                                     scene.camera),
    }
    for message, other in cases.items():
        with pytest.raises(ValidationError, match="gbuffer: it was made from " + message):
            renderer.render(other, 24, 16, gbuffer=first.gbuffer)
    # the record survives pickling (as digests), and still refuses
    restored = pickle.loads(pickle.dumps(first.gbuffer))
    renderer.render(relight, 24, 16, gbuffer=restored)
    with pytest.raises(ValidationError, match="another mesh"):
        renderer.render(cases["another mesh for objects\\[0\\]"], 24, 16, gbuffer=restored)


def _hand_built(gb, **changes):
    """A GBuffer made by hand from gb's arrays (copies), with some replaced."""
    arrays = dict(face_id=gb.face_id.copy(), material_id=gb.material_id.copy(), depth=gb.depth.copy(),
                  position_planes=gb.position_planes.copy(), normal_planes=gb.normal_planes.copy(),
                  bary_planes=gb.bary_planes.copy())
    arrays.update(changes)
    return clshade.GBuffer(**arrays)


def test_a_hand_built_gbuffer_has_its_arrays_checked_before_any_kernel(renderer):
    """The kernels index face data by face id and read each plane as its dtype
    says, unchecked: an id past the last face crashed the flat and Gouraud
    resolves (a segmentation fault), NaN planes gave NaN images."""
    from conftest import simple_scene
    scene = simple_scene()
    gb = renderer.render(scene, 24, 16).gbuffer
    n_faces = len(scene.objects[0].mesh.faces)
    for shading in ("flat", "gouraud", "phong"):         # a good hand-built one relights as the original
        assert np.array_equal(renderer.render(scene, 24, 16, shading=shading, gbuffer=_hand_built(gb)).color,
                              renderer.render(scene, 24, 16, shading=shading, gbuffer=gb).color)
    covered = gb.face_id >= 0
    nan = gb.bary_planes.copy()
    nan[:, covered] = np.nan
    cases = [
        (dict(face_id=np.where(covered, n_faces, -1).astype(np.int32)), r"face_id: expected -1 \(empty\) or ids"),
        (dict(face_id=np.where(covered, -2, -1).astype(np.int32)), r"face_id: expected -1 \(empty\) or ids"),
        (dict(face_id=gb.face_id.astype(np.float32)), r"face_id: expected an \(H, W\) int32 array"),
        (dict(face_id=gb.face_id.reshape(-1)), r"face_id: expected an \(H, W\) int32 array"),
        (dict(material_id=np.where(covered, 1, -1).astype(np.int32)), "material_id: expected -1 .* 1 materials"),
        (dict(depth=np.full(gb.face_id.shape, np.nan, np.float32)), r"depth: expected window depths in \[0, 1\]"),
        (dict(bary_planes=nan), r"bary_planes: expected finite barycentrics"),
        (dict(bary_planes=gb.bary_planes[:, :, :10].copy()), r"bary_planes: expected a \(3, 16, 24\) float32"),
        (dict(position_planes=gb.position_planes.astype(np.float64)), "position_planes: expected .* float32"),
        (dict(normal_planes=np.full_like(gb.normal_planes, np.inf)), "normal_planes: expected finite values"),
    ]
    for changes, message in cases:
        for shading in ("flat", "gouraud", "phong"):
            with pytest.raises(ValidationError, match="gbuffer." + message):
                renderer.render(scene, 24, 16, shading=shading, gbuffer=_hand_built(gb, **changes))


def test_the_gbuffer_check_costs_nothing_per_frame():
    import time
    from conftest import simple_scene
    from clshade.render import GeometryKey
    scene = simple_scene()
    key = GeometryKey(scene)
    t0 = time.perf_counter()
    for _ in range(1000):
        assert key.mismatch(scene) is None
    assert (time.perf_counter() - t0) / 1000 < 1e-3
    assert "digest" not in scene.objects[0].mesh.__dict__     # the same mesh object: never hashed


# -- item 8: culling is conservative for every camera the Camera accepts -----------------

CAMERAS = [(near, far, projection) for near, far in ((1e-8, 1e9), (1.0, 1e16), (1e-3, 1e20), (0.1, 100.0),
                                                     (1e-30, 10.0), (3.9, 4.1))
           for projection in ("perspective", "orthographic")]


@pytest.mark.parametrize("near, far, projection", CAMERAS)
def test_culling_keeps_every_light_that_lights_something(renderer, near, far, projection):
    from conftest import simple_scene
    if projection == "perspective":
        camera = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), near=near, far=far)
    else:
        camera = clshade.Camera.orthographic((0, 0, 4), (0, 0, 0), (0, 1, 0), height=3, near=near, far=far)
    lights = [clshade.SpotLight((0, 3, 0), (0, -1, 0), 30, diffuse=(0.2, 0.9, 0.2), ambient=(0, 0, 0)),
              clshade.PointLight((1, 1, 1.5), diffuse=(0.9, 0.2, 0.2), range=2.0, ambient=(0, 0, 0)),
              clshade.PointLight((0, 0, 50), range=1.0)]        # this one reaches nothing: may be dropped
    scene = simple_scene(lights=lights, camera=camera)
    plan = renderer.plan(scene, 32, 24)
    kept = {type(light).__name__ + str(light.range) for light in plan.lights}
    assert kept >= {"SpotLightNone", "PointLight2.0"}, plan.explain()
    for shading in ("phong", "gouraud"):
        special = renderer.render(scene, 32, 24, shading=shading)
        uber = renderer.render(scene, 32, 24, shading=shading, specialize=False)
        assert np.all(np.isfinite(special.color))
        assert np.max(np.abs(special.color - uber.color)) <= 1e-6, (shading, plan.explain())


# -- item 1: one Renderer shared by threads -----------------------------------------------

def test_threads_sharing_a_renderer_get_the_serial_results_bit_for_bit(renderer):
    # switching threads every 0.1 ms lands switches between set_args and the
    # enqueue of a shared kernel, and inside the program cache's builds
    from concurrent.futures import ThreadPoolExecutor
    from conftest import simple_scene
    fresh = clshade.Renderer(renderer.device)          # empty program cache: the builds race too
    scenes = [simple_scene(lights=[clshade.PointLight((x, 2.0, 3.0)),
                                   clshade.PointLight((0, 1, 1.5), range=2.0 + x)]) for x in (-1.0, 0.0, 1.0)]
    rng = np.random.default_rng(5)
    points = [(rng.normal(size=(n, 3)) - [0, 0, 3], rng.normal(size=(n, 3))) for n in (5, 64, 203)]
    light = [clshade.PointLight((1, 2, 3), attenuation=(1, 0.1, 0.01))]

    def job(k):
        kind, i, mode = k
        if kind == "points":
            return fresh.shade_points(*points[i], clshade.Material(), light, precision=mode)
        return fresh.render(scenes[i], 40, 30, shading=mode, tiled=(mode == "phong" and i == 2) or None).color

    jobs = ([("render", i, s) for i in range(3) for s in clshade.SHADINGS]
            + [("points", i, p) for i in range(3) for p in ("float", "double")])
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    try:
        with ThreadPoolExecutor(4) as pool:
            got = list(pool.map(job, jobs * 4))
    finally:
        sys.setswitchinterval(old)
    want = {k: job(k) for k in jobs}                    # serially, afterwards, on the same renderer
    bad = [k for k, g in zip(jobs * 4, got) if not np.array_equal(g, want[k])]
    assert not bad, bad


# -- item 14: clear errors, one line, exit 2 ----------------------------------------------

def _cli(args, capsys):
    from clshade import cli
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("output", ["out/noext", "out.txt", "-", "", "existing_dir"])
def test_render_output_names_give_one_line_and_exit_2(scene_file, tmp_path, capsys, monkeypatch, output):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing_dir").mkdir()
    code, err = _cli(["render", scene_file, "-o", output], capsys)
    assert code == 2 and err.startswith("clshade: error: -o") and len(err.splitlines()) == 1, err
    assert "Traceback" not in err


def test_compare_output_that_is_a_file_gives_one_line(scene_file, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    code, err = _cli(["compare", scene_file, "-o", tmp_path / "file", "--no-montage"], capsys)
    assert code == 2 and err.startswith("clshade: error: -o") and len(err.splitlines()) == 1


def test_deeply_nested_toml_gives_one_line(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 600 + "]" * 600 + "\n")
    code, err = _cli(["render", path, "-o", tmp_path / "a.png"], capsys)
    assert code == 2 and "nested too deeply" in err and len(err.splitlines()) == 1
    with pytest.raises(ValidationError, match="nested too deeply"):
        scenefile.loads("x = " + "{ a = " * 600 + "1" + " }" * 600)


def test_pyopencl_ctx_that_names_no_device_gives_one_line(scene_file, tmp_path):
    env = dict(os.environ, PYOPENCL_CTX="7")
    env.pop("CLSHADE_DEVICE", None)
    r = subprocess.run([sys.executable, "-m", "clshade.cli", "render", str(scene_file), "-o", str(tmp_path / "a.png")],
                       capture_output=True, text=True, env=env, timeout=120, cwd=str(ROOT))
    assert r.returncode == 2 and "PYOPENCL_CTX" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_an_unusable_cache_folder_gives_one_line_that_says_what_to_do(scene_file, tmp_path):
    """pyopencl keeps built kernels in the user cache folder; where it cannot
    (HOME a file here: no folder can be made below it, even as root) it raises
    a KeyError of its own.  The message names the folder and the way out, and
    the way it names works."""
    (tmp_path / "home").write_text("")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYOPENCL_") and k != "XDG_CACHE_HOME"}
    env.update(HOME=str(tmp_path / "home"), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("CLSHADE_DEVICE", None)
    command = [sys.executable, "-m", "clshade.cli", "render", str(scene_file), "-o", str(tmp_path / "a.png")]
    r = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, cwd=str(ROOT))
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and last.startswith("clshade: error: building "), r.stderr[-2000:]
    assert "cache folder" in last and "home/.cache" in last and "XDG_CACHE_HOME" in last, last
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    r = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, cwd=str(ROOT))
    assert r.returncode == 0 and (tmp_path / "a.png").is_file(), r.stderr[-2000:]


@pytest.mark.parametrize("bad, message", [("lights", "lights: expected a PointLight"),
                                          ("objects", "objects: expected a clshade.Object")])
def test_scene_with_none_names_the_argument(bad, message):
    from conftest import simple_scene
    s = simple_scene()
    kwargs = dict(objects=s.objects, lights=s.lights, camera=s.camera)
    kwargs[bad] = None
    with pytest.raises(ValidationError, match=message):
        clshade.Scene(**kwargs)


def test_scene_paths_that_are_not_files(tmp_path, capsys):
    for path, message in (("/dev/zero", "not a regular file"), (tmp_path, "directory")):
        with pytest.raises(ValidationError, match=message):
            scenefile.load(path)
        code, err = _cli(["render", path, "-o", tmp_path / "a.png"], capsys)
        assert code == 2 and message in err
    loop = tmp_path / "loop.toml"
    loop.symlink_to(loop)
    with pytest.raises(ValidationError, match="loop"):
        scenefile.load(loop)


def test_mesh_paths_that_are_not_files(tmp_path):
    (tmp_path / "meshdir").mkdir()
    (tmp_path / "loop.ply").symlink_to(tmp_path / "loop.ply")
    for name, message in (("meshdir", "directory"), ("loop.ply", "loop"), ("/dev/zero", "not a regular file")):
        text = SMALL_SCENE.replace('mesh = "sphere"\nargs = { theta = 12, phi = 6 }', f'mesh = "{name}"')
        with pytest.raises(ValidationError, match=r"objects\[0\]\.mesh.*" + message):
            scenefile.loads(text, tmp_path)
        with pytest.raises(ValidationError, match=message):
            clshade.Mesh.read(tmp_path / name)


def test_a_garbage_vtk_file_prints_nothing_from_vtk(tmp_path):
    path = tmp_path / "garbage.vtk"
    path.write_bytes(np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    r = run_python(f"""
        import clshade
        try:
            clshade.Mesh.read({str(path)!r})
        except clshade.ValidationError as exc:
            print("refused")
    """)
    assert r.stdout.strip() == "refused" and "WARN" not in r.stderr and "ERR" not in r.stderr, r.stderr


def test_scenefile_toon_is_checked_at_once():
    sf = scenefile.loads(SMALL_SCENE)
    for bad in ("abc", [2.0], [], None, False):
        with pytest.raises(ValidationError, match="toon"):
            scenefile.SceneFile(sf.scene, toon=bad)
    assert scenefile.SceneFile(sf.scene, toon=[0.5, 0.1]).toon == (0.5, 0.1)


@pytest.mark.parametrize("face_id", [[2 ** 40], [0.5], [-2], [True]])
def test_interpolate_colors_face_ids_are_checked(renderer, face_id):
    with pytest.raises(ValidationError, match="face_id"):
        renderer.interpolate_colors(face_id, [[1, 0, 0]], [[0, 1, 2]], np.ones((3, 4)))


# -- item 3: mesh headers that promise more than the file holds ---------------------------

PLY_HEADER = ("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n")


@pytest.mark.parametrize("n, fmt", [(2147483648, "ascii"), (-5, "ascii"), (2147483647, "ascii"),
                                    (100000000, "binary_little_endian"), ("1e3", "ascii")])
def test_crafted_ply_counts_are_refused_not_crashed_on(tmp_path, n, fmt):
    path = tmp_path / "crafted.ply"
    path.write_text(PLY_HEADER.format(n=n, fmt=fmt) + "0 0 0\n0 1 0\n1 0 0\n3 0 1 2\n")
    # in a child: before the check, VTK ended the process (exit 139 or 134)
    r = run_python(f"""
        import clshade
        try:
            clshade.Mesh.read({str(path)!r})
        except clshade.ValidationError as exc:
            print(exc)
    """)
    assert r.returncode == 0 and "crafted.ply" in r.stdout, (r.returncode, r.stderr[-500:])


def test_a_ply_whose_counts_fit_still_reads(tmp_path):
    path = tmp_path / "ok.ply"
    path.write_text(PLY_HEADER.format(n=3, fmt="ascii") + "0 0 0\n0 1 0\n1 0 0\n3 0 1 2\n")
    assert clshade.Mesh.read(path).n_faces == 1


def test_a_binary_stl_with_a_crafted_count_is_refused(tmp_path):
    path = tmp_path / "crafted.stl"
    path.write_bytes(b"\0" * 80 + (2 ** 31).to_bytes(4, "little") + b"\0" * 50)
    r = run_python(f"""
        import clshade
        try:
            clshade.Mesh.read({str(path)!r})
        except clshade.ValidationError as exc:
            print(exc)
    """)
    assert r.returncode == 0 and "triangles" in r.stdout, (r.returncode, r.stderr[-500:])


# -- item 4: built-in meshes are bounded ----------------------------------------------------

@pytest.mark.parametrize("args, message", [("theta = 100000, phi = 100000", "triangles"),
                                           ("theta = 99999999999999999", "segments"),
                                           ("theta = 2", "segments"),
                                           ("radius = 1e300", "radius")])
def test_unbounded_builtin_meshes_are_refused_with_exit_2(tmp_path, args, message):
    path = tmp_path / "big.toml"
    path.write_text(SMALL_SCENE.replace("args = { theta = 12, phi = 6 }", f"args = {{ {args} }}"))
    r = subprocess.run([sys.executable, "-m", "clshade.cli", "render", str(path), "-o", str(tmp_path / "a.png")],
                       capture_output=True, text=True, timeout=120, cwd=str(ROOT),
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), preexec_fn=_limit_memory)
    err = r.stderr.strip()
    assert r.returncode == 2 and err.startswith("clshade: error: objects[0].args.") and message in err, err
    assert len(err.splitlines()) == 1


def test_builtin_mesh_bounds_in_python():
    from clshade import shapes
    r = run_python("""
        import clshade
        from clshade import shapes
        try:
            shapes.torus(u=10 ** 5, v=10 ** 5)
        except clshade.ValidationError as exc:
            print(exc)
    """)
    assert r.returncode == 0 and "triangles" in r.stdout, (r.returncode, r.stderr[-500:])
    with pytest.raises(ValidationError, match="resolution"):
        shapes.plane(resolution=0)
    assert shapes.plane(resolution=3).n_faces == 18


# -- item 7: save writes only TOML that load reads ------------------------------------------

def test_names_with_control_characters_survive_save_and_load(tmp_path):
    sf = scenefile.loads(SMALL_SCENE)
    material = sf.scene.objects[0].material
    name = "odd\x7fname " + "".join(map(chr, range(32))) + '"\\ é'
    odd = scenefile.SceneFile(sf.scene, meshes=sf.meshes, material_names=((name, material),))
    back = scenefile.load(scenefile.save(odd, tmp_path / "odd.toml"))
    assert [n for n, _ in back.material_names] == [name]
    with pytest.raises(ValidationError, match="surrogate"):
        scenefile.dumps(scenefile.SceneFile(sf.scene, meshes=sf.meshes, material_names=(("\ud800", material),)))


# -- item 13: the kernel-variant cache is bounded; no compiler chatter ---------------------

def test_the_program_cache_keeps_at_most_max_variants(renderer):
    from clshade.programs import MAX_VARIANTS
    r = clshade.Renderer(renderer.device)
    assert r.programs.max_variants == MAX_VARIANTS
    r.programs.max_variants = 3
    p, n = [[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]]

    def lights(count):
        return [clshade.PointLight((k, 1, 3)) for k in range(count)]
    for count in range(1, 7):
        r.shade_points(p, n, clshade.Material(), lights(count))
        assert len(r.programs.variants()) <= 3
    builds = r.programs.builds
    r.shade_points(p, n, clshade.Material(), lights(6))      # kept: no build
    r.shade_points(p, n, clshade.Material(), lights(4))      # kept, and now the most recent
    r.shade_points(p, n, clshade.Material(), lights(7))      # new: drops 5, the least recent
    assert r.programs.builds == builds + 1
    r.shade_points(p, n, clshade.Material(), lights(4))
    assert r.programs.builds == builds + 1
    r.shade_points(p, n, clshade.Material(), lights(1))      # dropped long ago: built again
    assert r.programs.builds == builds + 2
    got = r.shade_points(p, n, clshade.Material(), lights(1))
    np.testing.assert_allclose(got, reference.shade_points(p, n, clshade.Material(), lights(1)), atol=1e-5)
    r.programs.max_variants = 1
    assert len(r.programs.variants()) == 1
    with pytest.raises(ValidationError, match="max_variants"):
        r.programs.max_variants = 0


def test_many_light_variants_build_without_compiler_warnings():
    # from about 30 lights clang said "loop not unrolled" on every such build
    r = run_python("""
        import warnings, sys
        import numpy as np, clshade
        sys.path.insert(0, "tests")
        from conftest import simple_scene
        warnings.simplefilter("error")
        lights = [clshade.PointLight((np.cos(k), np.sin(k), 3), attenuation=(1, 0.1, 0)) for k in range(31)]
        clshade.Renderer().render(simple_scene(lights=lights), 16, 12, shading="phong")
        print("ok")
    """, POCL_KERNEL_CACHE="0", PYOPENCL_NO_CACHE="1")   # really compile: no disk cache serves an old build
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-1500:]
    assert "warning" not in r.stderr, r.stderr[-1500:]


def _ply_triangle(fmt: str, faces: str | bytes, n_faces: int = 1) -> bytes:
    head = PLY_HEADER.replace("element face 1", f"element face {n_faces}").format(n=3, fmt=fmt).encode()
    if fmt == "ascii":
        return head + b"0 0 0\n0 1 0\n1 0 0\n" + faces
    return head + np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0]], "<f4").tobytes() + faces


@pytest.mark.parametrize("name, content, message", [
    ("oob-binary", _ply_triangle("binary_little_endian", b"\x03" + np.array([0, 1, 500000], "<i4").tobytes()),
     "not there"),
    ("short-binary", _ply_triangle("binary_little_endian", b"\xc8" + np.array([0, 1, 2], "<i4").tobytes()),
     "past the end"),
    ("oob-ascii", _ply_triangle("ascii", b"3 0 1 500000\n"), "not there"),
    ("mixed-ascii", _ply_triangle("ascii", b"3 0 1 2\n4 0 1 2 7\n", 2), "not there"),
    ("mixed-binary", _ply_triangle("binary_little_endian", b"\x03" + np.array([0, 1, 2], "<i4").tobytes()
                                   + b"\x04" + np.array([0, 1, 2, -1], "<i4").tobytes(), 2), "not there"),
])
def test_ply_faces_that_name_missing_vertices_or_run_short_are_refused(tmp_path, name, content, message):
    # VTK's PLY reader trusts both and segfaulted (found by bench/reliability.py's fuzzing)
    path = tmp_path / f"{name}.ply"
    path.write_bytes(content)
    r = run_python(f"""
        import clshade
        try:
            clshade.Mesh.read({str(path)!r})
        except clshade.ValidationError as exc:
            print(exc)
    """)
    assert r.returncode == 0 and message in r.stdout, (r.returncode, r.stdout, r.stderr[-500:])


def test_good_ply_files_still_read(tmp_path):
    from clshade import shapes
    mesh = shapes.sphere(1.0, 16, 8)
    for binary in (True, False):
        path = tmp_path / f"s{binary}.ply"
        mesh.to_pyvista(normals=False).save(str(path), binary=binary)
        back = clshade.Mesh.read(path)
        assert back.n_faces == mesh.n_faces
    quads = _ply_triangle("ascii", b"3 0 1 2\n3 2 1 0\n", 2)
    (tmp_path / "two.ply").write_bytes(quads)
    assert clshade.Mesh.read(tmp_path / "two.ply").n_faces == 2


def test_view_screenshot_is_written_whole_and_not_through_links(scene_file, tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "shot.png").symlink_to(victim)
    code, err = _cli(["view", scene_file, "--screenshot", tmp_path / "shot.png"], capsys)
    assert code == 2 and err.startswith("clshade: error: --screenshot") and "symbolic link" in err
    assert victim.read_text() == "precious"
    code, err = _cli(["view", scene_file, "--screenshot", tmp_path / "shot.txt"], capsys)
    assert code == 2 and ".png" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml", "shot.png", "victim.txt"]


def test_a_name_ending_in_a_slash_is_refused_not_taken_as_a_file(tmp_path):
    from clshade import atomicio
    with pytest.raises(ValidationError, match="expected a file name, got the folder name"):
        atomicio.write_bytes(str(tmp_path / "x.png") + "/", b"x")
    assert list(tmp_path.iterdir()) == []


def test_compare_into_a_dangling_link_gives_one_line(scene_file, tmp_path, capsys):
    from clshade import cli
    (tmp_path / "out").symlink_to(tmp_path / "nowhere")
    assert cli.main(["compare", str(scene_file), "-o", str(tmp_path / "out"), "--no-montage"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "symbolic link to nothing" in err, err
    assert not (tmp_path / "nowhere").exists()
