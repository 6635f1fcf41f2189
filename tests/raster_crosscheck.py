"""pytest plugin: every rasterize call the test suite makes also runs the
numpy reference and fails unless the two G-buffers are the same bit for bit
(the planes made now; those left for the first use are compared by
test_raster_compiled.py).

    python -m pytest -p tests.raster_crosscheck        (from the repository root)
"""
import numpy as np
import pytest

from clshade import raster

COMPARED = [0]          # calls compared, reported at the end of the session
FIELDS = ("face_id", "material_id", "depth", "bary_planes", "position_planes", "normal_planes")
#: the GBuffer.pending name of each field's plane (face ids and materials are always made)
PLANE = {"depth": "depth", "bary_planes": "barycentric", "position_planes": "position", "normal_planes": "normal"}


def _checked(original):
    def rasterize(geometry, projection, width, height, *args, backend="numba", **kwargs):
        got = original(geometry, projection, width, height, *args, backend=backend, **kwargs)
        if backend == "numba":
            ref = original(geometry, projection, width, height, *args, backend="numpy", **kwargs)
            pending = got.pending
            for field in FIELDS:
                if PLANE.get(field) in pending:
                    continue        # left for the first use: not made here (that would change the test)
                a, b = getattr(ref, field), getattr(got, field)
                if a.dtype != b.dtype or not np.array_equal(np.ascontiguousarray(a).view(np.uint8),
                                                            np.ascontiguousarray(b).view(np.uint8)):
                    pytest.fail(f"raster backends differ in {field} ({width}x{height})")
            COMPARED[0] += 1
        return got
    return rasterize


@pytest.fixture(autouse=True)
def _crosscheck_rasterize(monkeypatch):
    import sys
    original = raster.rasterize
    checked = _checked(original)
    # every module that imported the function (clshade's, the tests') gets the checked one
    for name, module in list(sys.modules.items()):
        if (name.startswith("clshade") or name.startswith("test_")) and getattr(module, "rasterize", None) is original:
            monkeypatch.setattr(module, "rasterize", checked)


def pytest_terminal_summary(terminalreporter):
    terminalreporter.write_line(f"raster_crosscheck: {COMPARED[0]} rasterize calls compared with the numpy reference")
