"""clshade.arrays.ArrayPool: arrays are reused only once nothing refers to
them; a G-buffer or Frame the caller holds (or any view of its arrays) is
never overwritten by later frames."""
import gc
import threading

import numpy as np
import pytest

import clshade
from clshade import arrays, shapes
from clshade.arrays import ArrayPool
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize

from conftest import simple_scene


def test_released_array_is_reused():
    pool = ArrayPool()
    a = pool.empty((4, 5), np.float32)
    address = a.ctypes.data
    del a
    b = pool.empty((4, 5), np.float32)
    assert b.ctypes.data == address and b.shape == (4, 5) and b.dtype == np.float32


def test_held_array_or_view_is_never_handed_out_again():
    pool = ArrayPool()
    a = pool.empty(100, np.int32)
    view = a[10:20]
    del a
    b = pool.empty(100, np.int32)               # the view keeps the first array in use
    assert not np.shares_memory(b, view)
    del view
    c = pool.empty(100, np.int32)               # now it is free again
    assert not np.shares_memory(c, b)
    reshaped = c.reshape(10, 10).T              # a view of a view: its base is still the owner
    del c
    d = pool.empty(100, np.int32)
    assert not np.shares_memory(d, reshaped) and not np.shares_memory(d, b)


def test_other_shapes_and_dtypes_get_other_arrays():
    pool = ArrayPool()
    a = pool.empty((8, 8), np.float32)
    address = a.ctypes.data
    del a
    b = pool.empty((8, 8), np.int32)
    c = pool.empty((4, 16), np.float32)
    assert b.ctypes.data != address and c.ctypes.data != address and c.shape == (4, 16)
    assert pool.empty((8, 8), np.float32).ctypes.data == address


def test_kept_bytes_are_bounded():
    pool = ArrayPool(max_bytes=1000)
    held = [pool.empty(100, np.float64) for _ in range(3)]     # 800 bytes each: one kept
    assert pool.nbytes == 800
    del held
    big = pool.empty(2000, np.uint8)                            # over the bound: never kept
    assert pool.nbytes <= 1000
    del big
    small = [pool.empty(50, np.float32) for _ in range(4)]      # 200 bytes each: the free 800 go first
    assert pool.nbytes <= 1000 and len(small) == 4
    assert ArrayPool(max_bytes=0).empty(10, np.uint8).size == 10 and ArrayPool(0).nbytes == 0


def test_no_array_goes_to_two_threads_at_once():
    pool = ArrayPool()
    errors = []

    def work(k):
        for _ in range(200):
            a = pool.empty(64, np.int64)
            a.fill(k)
            if not np.all(a == k):            # another thread wrote into the same array
                errors.append(k)
    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_held_gbuffer_is_not_overwritten_and_a_released_one_is_reused(backend):
    pool = ArrayPool()
    scene = simple_scene(mesh=shapes.torus())
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(64 / 48)
    other = simple_scene(mesh=shapes.sphere(), camera=clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
    other_geom = eye_space_geometry(other)
    kept = rasterize(geom, proj, 64, 48, attributes=False, backend=backend, arrays=pool)
    copies = {f: getattr(kept, f).copy() for f in ("face_id", "material_id", "depth", "bary_planes")}
    depth_view = kept.depth[::2]
    for _ in range(3):
        rasterize(other_geom, proj, 64, 48, backend=backend, arrays=pool)
    for field, copy in copies.items():
        assert np.array_equal(getattr(kept, field), copy), field
    # the held G-buffer's lazy planes are still its own
    ref = rasterize(geom, proj, 64, 48, backend="numpy", arrays=ArrayPool(0))
    assert np.array_equal(kept.position_planes, ref.position_planes)
    address = kept.face_id.ctypes.data
    del kept, copies
    gc.disable()                 # released by reference counting alone: a G-buffer is in no cycle
    try:
        again = rasterize(geom, proj, 64, 48, attributes=False, backend=backend, arrays=pool)
        again2 = rasterize(geom, proj, 64, 48, attributes=False, backend=backend, arrays=pool)
        addresses = {again.face_id.ctypes.data, again.material_id.ctypes.data,
                     again2.face_id.ctypes.data, again2.material_id.ctypes.data}
        assert address in addresses
        # the depth plane is still held through a view: not reused
        assert not np.shares_memory(depth_view, again.depth) and not np.shares_memory(depth_view, again2.depth)
    finally:
        gc.enable()


def test_held_frames_are_never_overwritten(renderer):
    scene = simple_scene(mesh=shapes.torus())
    first = renderer.render(scene, 48, 32)
    color = first.color.copy()
    face = first.gbuffer.face_id.copy()
    part = renderer.render(scene, 48, 32).color[4:8]            # a view of another frame's colour
    part_copy = part.copy()
    lit = simple_scene(mesh=shapes.sphere(), lights=[clshade.PointLight((-3, 2, 4), diffuse=(0.2, 0.9, 0.3))],
                       background=(0.3, 0.1, 0.1, 1.0))
    frames = [renderer.render(lit, 48, 32) for _ in range(4)]
    assert np.array_equal(first.color, color) and np.array_equal(first.gbuffer.face_id, face)
    assert np.array_equal(part, part_copy)
    for f in frames:
        assert not np.shares_memory(f.color, first.color) and not np.shares_memory(f.color, part)
    assert np.array_equal(frames[0].color, frames[-1].color)


def test_the_default_pool_serves_rasterize_calls_without_one():
    assert isinstance(arrays.DEFAULT, ArrayPool)
    scene = simple_scene()
    geom = eye_space_geometry(scene)
    gb = rasterize(geom, scene.camera.projection_matrix(1.0), 16, 16, backend="numpy")
    assert any(o is gb.face_id.base for owners in arrays.DEFAULT._owners.values() for o in owners)


def _offset(a: np.ndarray, alignment: int) -> int:
    return a.__array_interface__["data"][0] % alignment


@pytest.mark.parametrize("shape, dtype", [(1, np.uint8), ((3, 7), np.float32), ((2, 1080, 1920), np.float32),
                                          (12345, np.int32), ((5, 3), np.float64)])
def test_pool_arrays_start_at_a_page(shape, dtype):
    """Kept, reused and untracked arrays alike: a zero-copy OpenCL buffer
    may wrap only an array aligned to the device's base alignment."""
    assert arrays.ALIGNMENT >= 128 and arrays.ALIGNMENT & (arrays.ALIGNMENT - 1) == 0
    pool = ArrayPool()
    a = pool.empty(shape, dtype)
    address = a.ctypes.data
    del a
    b = pool.empty(shape, dtype)                    # the same one again
    untracked = ArrayPool(max_bytes=0).empty(shape, dtype)
    for x in (b, untracked):
        assert _offset(x, arrays.ALIGNMENT) == 0
        assert x.shape == (shape if isinstance(shape, tuple) else (shape,)) and x.dtype == dtype
        assert x.flags.c_contiguous and x.flags.writeable
    assert b.ctypes.data == address
    b[...] = 3                                      # the whole array is writable memory
    assert np.all(b == 3)
    assert pool.empty((0, 4), dtype).shape == (0, 4)


def test_an_aligned_array_is_the_base_of_its_views():
    """What the pool's reference counts rely on: a view (of a view) refers
    to the owner, so holding any view keeps the owner in use."""
    a = arrays.aligned_empty((4, 6), np.float32)
    assert not isinstance(a.base, np.ndarray)
    assert a[1:].base is a and a.T[::2].base is a and a.reshape(-1).base is a


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_a_forked_process_writes_its_own_copy():
    """The local batch pool forks: a child's frames must not land in the
    parent's arrays (private memory, not shared)."""
    import os
    a = arrays.aligned_empty(1000, np.int64)
    a[...] = 1
    pid = os.fork()
    if pid == 0:                     # child: write and leave at once
        a[...] = 2
        os._exit(0)
    os.waitpid(pid, 0)
    assert np.all(a == 1)


def test_a_frames_arrays_are_aligned_for_the_device(renderer):
    """The arrays a frame's buffers wrap (colour, the G-buffer's ids and
    barycentric planes, from which the device interpolates positions and
    normals) start at the device's base address alignment
    (CL_DEVICE_MEM_BASE_ADDR_ALIGN, in bits)."""
    align = max(renderer.device.mem_base_addr_align // 8, 1)
    frame = renderer.render(simple_scene(mesh=shapes.torus()), 40, 24, shading="phong")
    gb = frame.gbuffer
    for name, a in (("color", frame.color), ("face_id", gb.face_id), ("material_id", gb.material_id),
                    ("bary", gb.bary_planes)):
        assert _offset(a, align) == 0, name


def test_the_faces_a_frame_uploads_are_aligned_for_the_device(renderer):
    """A Phong frame also wraps the scene's faces (the device interpolates
    through them): a mesh's own faces (one object) and the faces of several
    objects end to end (from the renderer's pool) start at the device's base
    address alignment, which Intel's CPU runtime needs to wrap them without
    copying them on every frame."""
    align = max(renderer.device.mem_base_addr_align // 8, 1)
    misaligned = np.zeros(3 * 40 + 1, np.int32)[1:].reshape(40, 3)     # 4 bytes past numpy's alignment
    assert _offset(misaligned, align) != 0
    mesh = clshade.Mesh(shapes.torus().vertices, misaligned % shapes.torus().n_vertices)
    assert _offset(mesh.faces, align) == 0 and mesh.faces.dtype == np.int32
    assert np.array_equal(mesh.faces, misaligned % shapes.torus().n_vertices)
    two = clshade.Scene([clshade.Object(shapes.torus()), clshade.Object(shapes.cube(1.0))],
                        simple_scene().lights, simple_scene().camera)
    geometry = eye_space_geometry(two, arrays=renderer.memory.host)
    assert _offset(geometry.faces, align) == 0
    assert np.array_equal(geometry.faces, np.concatenate([shapes.torus().faces,
                                                          shapes.cube(1.0).faces + shapes.torus().n_vertices]))
