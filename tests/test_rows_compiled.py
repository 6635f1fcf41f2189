"""The compiled vertex passes (clshade.rows_compiled) against their numpy
references, bit for bit: clshade.transforms.apply_rows and
clshade.normals.unit_rows give what apply_rows_numpy and unit_rows_numpy
give, for any finite input (hypothesis), including rows whose squares
overflow or underflow and exactly zero rows."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from clshade import fallback, normals, rows_compiled, transforms

pytestmark = pytest.mark.skipif(rows_compiled.kernels() is None, reason="numba unavailable")


@pytest.fixture(autouse=True)
def compiled_for_any_size(monkeypatch):
    # the callers use the compiled passes from MIN_ROWS rows on; test them on small inputs too
    monkeypatch.setattr(rows_compiled, "MIN_ROWS", 0)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
moderate = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=64)


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), np.argwhere(a != b)[:5]


@settings(max_examples=60, deadline=None)
@given(m=hnp.arrays(np.float64, (4, 4), elements=moderate),
       p=hnp.arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)), elements=moderate),
       rows=st.sampled_from([1, 3, 4]), affine=st.booleans())
def test_apply_rows_bitwise_equal_to_numpy(m, p, rows, affine):
    _same(transforms.apply_rows(m, p, rows, affine), transforms.apply_rows_numpy(m, p, rows, affine))


def test_apply_rows_large_and_strided_input():
    rng = np.random.default_rng(7)
    p = rng.normal(size=(50_000, 6))[:, ::2]            # not contiguous
    m = rng.normal(size=(4, 4))
    _same(transforms.transform_points(m, p), transforms.apply_rows_numpy(m, p, 3, True))


@settings(max_examples=80, deadline=None)
@given(v=hnp.arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)), elements=finite),
       eps=st.sampled_from([0.0, 1e-12, 0.5]))
def test_unit_rows_bitwise_equal_to_numpy(v, eps):
    _same(normals.unit_rows(v, eps), normals.unit_rows_numpy(v, eps))


def test_unit_rows_extremes():
    v = np.array([[0.0, 0.0, 0.0], [1e300, 1e300, 0.0], [1e-300, 0.0, -1e-300], [3.0, 4.0, 0.0],
                  [5e-324, 0.0, 0.0], [1e-7, 0.0, 0.0]])
    for eps in (0.0, 1e-6):
        got = normals.unit_rows(v, eps)
        _same(got, normals.unit_rows_numpy(v, eps))
    assert np.allclose(np.linalg.norm(normals.unit_rows(v)[1:], axis=1), 1.0)
    assert not normals.unit_rows(v).any(axis=1)[0]
    in_place = v.copy()                     # eye_space_geometry renormalises in place
    normals.unit_rows(in_place, out=in_place)
    _same(in_place, normals.unit_rows_numpy(v))


def test_numpy_fallback_when_numba_cannot_compile(monkeypatch):
    monkeypatch.setitem(rows_compiled._STATE, "kernels", None)       # as after a failed compile
    rng = np.random.default_rng(3)
    p, m = rng.normal(size=(100, 3)), rng.normal(size=(4, 4))
    _same(transforms.apply_rows(m, p, 3, True), transforms.apply_rows_numpy(m, p, 3, True))
    _same(normals.unit_rows(p), normals.unit_rows_numpy(p))


def test_small_inputs_stay_in_numpy(monkeypatch):
    monkeypatch.setattr(rows_compiled, "MIN_ROWS", 100)
    assert rows_compiled.for_rows(99) is None and rows_compiled.for_rows(100) is not None


@settings(max_examples=25, deadline=None)
@given(eye=st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)),
       ortho=st.booleans())
def test_hidden_back_faces_same_as_numpy(eye, ortho):
    import clshade
    from clshade import geometry, shapes
    if np.linalg.norm(eye) < 2.5:
        eye = (0.0, 0.0, 5.0)
    mesh = shapes.sphere(1.0, 24, 12)
    up = (0, 1, 0) if abs(eye[0]) + abs(eye[2]) > 1e-3 else (1, 0, 0)
    cam = (clshade.Camera.orthographic(eye, (0, 0, 0), up, height=3.0) if ortho
           else clshade.Camera.look_at(eye, (0, 0, 0), up))
    mv = cam.view
    verts = transforms.transform_points(mv, mesh.vertices)
    got = geometry.hidden_back_faces(mesh, verts, mv, cam)
    saved = rows_compiled._STATE["kernels"]
    rows_compiled._STATE["kernels"] = None
    try:
        want = geometry.hidden_back_faces(mesh, verts, mv, cam)
    finally:
        rows_compiled._STATE["kernels"] = saved
    assert (got is None) == (want is None)
    if got is not None:
        assert got.dtype == bool and np.array_equal(got, want)
        assert 0 < got.sum() < got.size


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_planes_are_the_transposed_rows_rounded_once(dtype):
    rng = np.random.default_rng(11)
    rows = rng.normal(size=(1000, 3)) * 10.0 ** rng.integers(-30, 30, size=(1000, 1))
    got = rows_compiled.planes(rows, dtype)
    want = rows.T.astype(dtype)
    assert got.flags.c_contiguous and got.dtype == dtype
    assert np.array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(m=hnp.arrays(np.float64, (4, 4), elements=moderate),
       p=hnp.arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)), elements=moderate))
def test_float32_rows_made_alongside_are_the_rows_rounded(m, p):
    rows32 = np.full(p.shape, np.nan, np.float32)
    got = transforms.apply_rows(m, p, 3, True, out_float32=rows32)
    _same(got, transforms.apply_rows_numpy(m, p, 3, True))
    assert np.array_equal(rows32.view(np.uint32), got.astype(np.float32).view(np.uint32))


def test_unit_rows_float32_alongside_includes_the_rescaled_rows():
    v = np.array([[0.0, 0.0, 0.0], [1e300, 1e300, 0.0], [1e-300, 0.0, -1e-300], [3.0, 4.0, 0.0]])
    rows32 = np.full(v.shape, np.nan, np.float32)
    got = normals.unit_rows(v, out_float32=rows32)
    _same(got, normals.unit_rows_numpy(v))
    assert np.array_equal(rows32, got.astype(np.float32))      # the numpy-scaled rows 1 and 2 too


def test_numpy_fallback_fills_the_float32_rows_too(monkeypatch):
    monkeypatch.setitem(rows_compiled._STATE, "kernels", None)       # as after a failed compile
    rng = np.random.default_rng(5)
    p, m = rng.normal(size=(50, 3)), rng.normal(size=(4, 4))
    for made, rows32 in ((lambda r: transforms.apply_rows(m, p, 3, True, out_float32=r),
                          transforms.apply_rows_numpy(m, p, 3, True)),
                         (lambda r: normals.unit_rows(p, out_float32=r), normals.unit_rows_numpy(p))):
        got32 = np.full((50, 3), np.nan, np.float32)
        _same(made(got32), rows32)
        assert np.array_equal(got32, rows32.astype(np.float32))


def _transformed_then_unit(m, v, eps=0.0):
    """The composition transform_unit_rows fuses, all in numpy."""
    return normals.unit_rows_numpy(transforms.apply_rows_numpy(m, v, 3, False), eps)


RECORD = rows_compiled.RECORD_WIDTH


@settings(max_examples=60, deadline=None)
@given(m=hnp.arrays(np.float64, (3, 3), elements=moderate),
       v=hnp.arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)), elements=moderate),
       eps=st.sampled_from([0.0, 1e-12, 0.5]))
def test_transform_unit_rows_is_the_transform_then_unit_rows_bit_for_bit(m, v, eps):
    records = np.full((v.shape[0], RECORD), np.nan, np.float32)
    got = normals.transform_unit_rows(m, v, eps, records=records)
    _same(got, _transformed_then_unit(m, v, eps))
    assert np.array_equal(records[:, 3:6].view(np.uint32), got.astype(np.float32).view(np.uint32))
    assert np.isnan(records[:, :3]).all() and np.isnan(records[:, 6:]).all()      # only its columns


def test_transform_unit_rows_over_several_chunks():
    """Row counts that fill several of the pass's chunks and end in a part
    of one, with rows the numpy code must rescale at the chunks' first and
    last rows: every row written once, in its place, the marks and the
    count where they belong."""
    chunk = rows_compiled.UNIT_CHUNK
    rng = np.random.default_rng(5)
    m = rng.normal(size=(3, 3))
    for n in (chunk - 1, chunk, chunk + 1, 3 * chunk + 37):
        v = rng.normal(size=(n, 3))
        for at in sorted({0, chunk - 1, chunk, n - 1} & set(range(n))):
            v[at] = (1e200, -1e200, 0.0) if at % 2 else (1e-200, 0.0, 1e-200)
        records = np.full((n, RECORD), np.nan, np.float32)
        got = normals.transform_unit_rows(m, v, 1e-12, records=records)
        _same(got, _transformed_then_unit(m, v, 1e-12))
        assert np.array_equal(records[:, 3:6].view(np.uint32), got.astype(np.float32).view(np.uint32))
        assert np.isnan(records[:, :3]).all() and np.isnan(records[:, 6:]).all()


def test_transform_unit_rows_extremes_and_fallback(monkeypatch):
    """Products whose squares overflow or underflow (scaled by the numpy
    code), exactly zero products; and the numpy fallback's result."""
    v = np.array([[0.0, 0.0, 0.0], [1e150, 1e150, 0.0], [1e-150, 0.0, -1e-150], [3.0, 4.0, 0.0],
                  [1e-7, 0.0, 0.0], [1.0, 2.0, 3.0]])
    m = np.array([[1e10, 0.0, 0.0], [0.0, 1e10, 0.0], [0.0, 0.0, -1e10]])        # products of 1e160, 1e-140
    for matrix in (m, 1.0 / m.clip(1e-300) * (m != 0), np.eye(3)):
        records = np.full((v.shape[0], RECORD), np.nan, np.float32)
        got = normals.transform_unit_rows(matrix, v, records=records)
        _same(got, _transformed_then_unit(matrix, v))
        assert np.array_equal(records[:, rows_compiled.NORMAL_COLUMN:rows_compiled.NORMAL_COLUMN + 3],
                              got.astype(np.float32))
    assert not got[0].any() and np.allclose(np.linalg.norm(got[1:], axis=1), 1.0)
    monkeypatch.setitem(rows_compiled._STATE, "kernels", None)       # as after a failed compile
    records = np.full((v.shape[0], RECORD), np.nan, np.float32)
    _same(normals.transform_unit_rows(m, v, records=records), _transformed_then_unit(m, v))
    assert np.array_equal(records[:, 3:6], _transformed_then_unit(m, v).astype(np.float32))


@settings(max_examples=40, deadline=None)
@given(m=hnp.arrays(np.float64, (4, 4), elements=moderate),
       p=hnp.arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)), elements=finite),
       limit=st.sampled_from([1.0, 1e6, 1e18]), z_limit=st.floats(-5, 5))
def test_eye_points_counts_what_the_checks_after_the_transform_find(m, p, limit, z_limit):
    """rows_compiled.eye_points: apply_rows' rows, the records' position
    columns (rounded) and zeroed last two, the number of rows with a
    coordinate outside +-limit or NaN (as validate.bounded_coordinates finds
    them), and of rows with z > z_limit."""
    kernels = rows_compiled.kernels()
    out = np.empty(p.shape)
    records = np.full((p.shape[0], RECORD), np.nan, np.float32)
    with np.errstate(all="ignore"):          # finite inputs whose products overflow: inf rows, counted as outside
        want = transforms.apply_rows_numpy(m, p, 3, True)
        want32 = want.astype(np.float32)
    outside, beyond = kernels.eye_points(m, np.ascontiguousarray(p).reshape(-1), out.reshape(-1),
                                         records.reshape(-1), True, limit, z_limit)
    _same(out, want)
    assert np.array_equal(records[:, :3].view(np.uint32), want32.view(np.uint32))
    assert np.isnan(records[:, 3:6]).all() and not records[:, 6:].any()
    assert outside == int(np.count_nonzero(~(np.abs(want) <= limit).all(axis=1)))
    assert beyond == int(np.count_nonzero(want[:, 2] > z_limit))


def test_compiled_soon_starts_the_build_and_does_not_wait_for_it(monkeypatch):
    # for_rows' callers run numpy while the passes compile: the first call starts
    # the build on a thread of its own, every call returns None until it is done,
    # the build runs once, and a failed build stays None (numpy from then on)
    import threading
    import time
    release, calls = threading.Event(), []

    def build():
        calls.append(1)
        assert release.wait(30)
        return "kernels"
    state, lock = {}, threading.Lock()
    assert rows_compiled.compiled_soon(state, lock, build, "test passes", "the same") is None
    assert rows_compiled.compiled_soon(state, lock, build, "test passes", "the same") is None
    release.set()
    deadline = time.monotonic() + 30
    while rows_compiled.compiled_soon(state, lock, build, "test passes", "the same") is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert rows_compiled.compiled_soon(state, lock, build, "test passes", "the same") == "kernels"
    assert calls == [1]

    def broken():
        raise RuntimeError("no compiler")
    state = {}
    monkeypatch.setattr(fallback, "_WARNED", set())
    with pytest.warns(RuntimeWarning, match="test passes cannot be used"):
        assert rows_compiled.compiled_soon(state, lock, broken, "test passes", "the same") is None
        deadline = time.monotonic() + 30
        while "kernels" not in state:
            assert time.monotonic() < deadline
            time.sleep(0.01)
    assert rows_compiled.compiled_soon(state, lock, broken, "test passes", "the same") is None
