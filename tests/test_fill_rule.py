"""Fill-rule ownership and sub-pixel snapping, for every rasterizer backend
(conftest.RASTERIZERS), with the expected coverage written down by hand.

An orthographic camera looks at the z = 0 plane so that pixel coordinates
(px, py) (row 0 at the top, pixel centres at +0.5) are world (px / 8 - 1,
1 - py / 8) on a 16 x 16 image: every pixel centre and every 1/256-pixel
step is exactly representable, so edges can pass exactly through centres.
Top-left rule: a centre exactly on a left or top edge is covered, one on a
right or bottom edge is not.
"""
import numpy as np
import pytest

import clshade
from clshade.geometry import eye_space_geometry

from conftest import rasterize_with

N = 16


def world(px, py):
    return [px / 8.0 - 1.0, 1.0 - py / 8.0, 0.0]


def covered(backend, corners_px, faces):
    """(N, N) bool coverage of the triangles faces over vertices corners_px (pixel coordinates)."""
    cam = clshade.Camera.orthographic((0, 0, 5), (0, 0, 0), (0, 1, 0), height=2.0, near=1, far=10)
    mesh = clshade.Mesh(np.array([world(x, y) for x, y in corners_px]), np.asarray(faces))
    scene = clshade.Scene([clshade.Object(mesh)], [clshade.PointLight((0, 0, 5))], cam)
    gb = rasterize_with(backend, eye_space_geometry(scene), cam.projection_matrix(1.0), N, N,
                        dtype=np.float64)
    return gb.covered


def centres():
    """(cx, cy): (N, N) pixel-centre coordinates."""
    yy, xx = np.mgrid[0:N, 0:N]
    return xx + 0.5, yy + 0.5


@pytest.mark.parametrize("split", [0, 1])
@pytest.mark.parametrize("winding", ["ccw", "cw"])
def test_rectangle_through_pixel_centres(rasterizer, split, winding):
    # Left edge x = 3.5 and top edge y = 2.5 run through the centres of
    # column 3 and row 2: covered.  Right edge x = 10.5 (column 10) and bottom
    # y = 8.5 (row 8): not.  So exactly columns 3..9, rows 2..7, whichever
    # diagonal splits the rectangle and whichever way round it is wound.
    quad = [(3.5, 2.5), (10.5, 2.5), (10.5, 8.5), (3.5, 8.5)]
    faces = [[0, 1, 2], [0, 2, 3]] if split == 0 else [[0, 1, 3], [1, 2, 3]]
    if winding == "cw":
        faces = [f[::-1] for f in faces]
    want = np.zeros((N, N), bool)
    want[2:8, 3:10] = True
    np.testing.assert_array_equal(covered(rasterizer, quad, faces), want)


def test_diagonal_edge_through_pixel_centres(rasterizer):
    # Two right triangles share the diagonal x + y = 15 from (12.5, 2.5) to
    # (2.5, 12.5), which runs through the centres of 11 pixels.  For the
    # upper-left triangle it is a right (and bottom) edge, for the lower-right
    # one a left (and top) edge: the centres on it belong to the lower-right one.
    pts = [(2.5, 2.5), (12.5, 2.5), (2.5, 12.5), (12.5, 12.5)]
    cx, cy = centres()
    upper_left = covered(rasterizer, pts, [[0, 1, 2]])
    lower_right = covered(rasterizer, pts, [[1, 3, 2]])
    np.testing.assert_array_equal(upper_left, (cx >= 2.5) & (cy >= 2.5) & (cx + cy < 15))
    np.testing.assert_array_equal(lower_right, (cx < 12.5) & (cy < 12.5) & (cx + cy >= 15))
    # the 9 between the two ends (each end also lies on a right or bottom edge of both)
    assert np.sum((cx + cy == 15) & lower_right) == 9 and not np.any((cx + cy == 15) & upper_left)
    # together: the square [2.5, 12.5)^2, each centre once
    assert not np.any(upper_left & lower_right)
    np.testing.assert_array_equal(upper_left | lower_right, (cx >= 2.5) & (cx < 12.5) & (cy >= 2.5) & (cy < 12.5))


def test_slanted_edges_through_pixel_centres(rasterizer):
    # The triangle a (4.5, 1.5), b (10.5, 13.5), c (1.5, 13.5): its right edge
    # a-b (x = 4.5 + (y - 1.5) / 2) passes through the centres of every other
    # row, its left edge c-a (x = 1.5 + (13.5 - y) / 4) through those of
    # every fourth, its bottom edge b-c (y = 13.5) through ten.  Worked out
    # here with the edge functions e = (x1 - x0)(cy - y0) - (y1 - y0)(cx - x0)
    # in exact arithmetic (every coordinate is a multiple of 1/2): with this
    # winding the inside is e > 0 and grad e = (-dy, dx) points inwards, so an
    # edge is left when dy < 0 (inside to its right) and top when dy = 0,
    # dx > 0 (inside below it, y down).  A centre is covered iff, for every
    # edge, e > 0, or e = 0 on a left or top edge.
    a, b, c = (4.5, 1.5), (10.5, 13.5), (1.5, 13.5)
    cx, cy = centres()
    want = np.ones((N, N), bool)
    on_left, on_right = np.zeros((N, N), bool), np.zeros((N, N), bool)
    for (x0, y0), (x1, y1) in ((a, b), (b, c), (c, a)):
        e = (x1 - x0) * (cy - y0) - (y1 - y0) * (cx - x0)
        dx, dy = x1 - x0, y1 - y0
        top_or_left = dy < 0 or (dy == 0 and dx > 0)
        want &= (e > 0) | ((e == 0) & top_or_left)
        (on_left if top_or_left else on_right)[e == 0] = True
    # the expectation does meet centres on both kinds of edge
    assert np.sum(on_left & want) >= 2 and np.sum(on_right & (cy < 13)) >= 5
    for winding in ([0, 1, 2], [0, 2, 1]):
        np.testing.assert_array_equal(covered(rasterizer, [a, b, c], [winding]), want)


# Snapping: vertices are rounded to 1/256 pixel.  A left edge 0.4/256 px to
# the right of the column-3 centres snaps onto them (covered); 0.6/256 px
# snaps to 1/256 right of them (not covered).  A right edge 0.4/256 px left
# of the column-10 centres snaps onto them (not covered); 0.6/256 px right of
# them snaps past them (covered).  Without snapping, or on a coarser or finer
# grid, one of these comes out the other way.
@pytest.mark.parametrize("left,right,cols", [
    (3.5 + 0.4 / 256, 10.5, (3, 10)), (3.5 + 0.6 / 256, 10.5, (4, 10)),
    (3.5, 10.5 - 0.4 / 256, (3, 10)), (3.5, 10.5 + 0.6 / 256, (3, 11)),
    (3.5 - 0.6 / 256, 10.5 - 0.6 / 256, (3, 10)), (3.5 + 1.4 / 256, 10.5 + 1.4 / 256, (4, 11)),
])
def test_vertices_snap_to_1_256_pixel(rasterizer, left, right, cols):
    quad = [(left, 2.5), (right, 2.5), (right, 8.5), (left, 8.5)]
    want = np.zeros((N, N), bool)
    want[2:8, cols[0]:cols[1]] = True
    np.testing.assert_array_equal(covered(rasterizer, quad, [[0, 1, 2], [0, 2, 3]]), want)


@pytest.mark.parametrize("top,bottom,rows", [
    (2.5 + 0.4 / 256, 8.5, (2, 8)), (2.5 + 0.6 / 256, 8.5, (3, 8)),
    (2.5, 8.5 - 0.4 / 256, (2, 8)), (2.5, 8.5 + 0.6 / 256, (2, 9)),
])
def test_vertices_snap_vertically_too(rasterizer, top, bottom, rows):
    quad = [(3.5, top), (10.5, top), (10.5, bottom), (3.5, bottom)]
    want = np.zeros((N, N), bool)
    want[rows[0]:rows[1], 3:10] = True
    np.testing.assert_array_equal(covered(rasterizer, quad, [[0, 1, 2], [0, 2, 3]]), want)
