"""The per-pixel lighting of kernels/lighting.h, vectorised numpy, float32.

Reads the bench's packed arrays (bench/peers/packing.py: lights
(n_lights, 16) eye space, products (n_materials, n_lights, 9), materials
(n_materials, 4)) and the G-buffer planes, and returns (n_pixels, 4) RGBA
float32.  Point, directional and spot lights, attenuation, Blinn specular;
the same guards (zero normal: ambient only; light at the point: L = N;
L = -E: no specular; x^0 = 1).  Only covered pixels are computed: that is
what a numpy programmer would write."""
from __future__ import annotations

import numpy as np

F = np.float32
GEOM_EPS = F(1e-30)
HALF_EPS = F(1e-6)


def _unit(x, y, z):
    m = np.maximum(np.abs(x), np.maximum(np.abs(y), np.abs(z)))
    ok = m > GEOM_EPS
    s = np.where(ok, m, F(1))
    x, y, z = x / s, y / s, z / s
    length = np.sqrt(x * x + y * y + z * z)
    inv = np.where(ok, F(1) / np.where(ok, length, F(1)), F(0))
    return x * inv, y * inv, z * inv, np.where(ok, m * length, F(0))


def _pow01(x, y):
    if y == 0:
        return np.ones_like(x)
    with np.errstate(divide="ignore", under="ignore"):
        return np.where(x > 0, np.power(np.maximum(x, F(0)), F(y)), F(0))


def shade(position_planes, normal_planes, material_id, lights, products, materials, background):
    """position_planes, normal_planes: (3, N) float32; material_id: (N,) int32
    (-1 empty); lights, products, materials: packed float arrays; background:
    4 floats.  Returns (N, 4) float32."""
    pos = np.asarray(position_planes, F).reshape(3, -1)
    nrm = np.asarray(normal_planes, F).reshape(3, -1)
    mat_all = np.asarray(material_id).reshape(-1)
    lights = np.asarray(lights, F)
    products = np.asarray(products, F)
    materials = np.asarray(materials, F)
    out = np.empty((mat_all.size, 4), F)
    out[:] = np.asarray(background, F)
    covered = np.flatnonzero(mat_all >= 0)
    px, py, pz = (pos[i, covered] for i in range(3))
    Nx, Ny, Nz, nlen = _unit(*(nrm[i, covered] for i in range(3)))
    has_n = nlen > 0
    Ex, Ey, Ez, elen = _unit(-px, -py, -pz)
    eye_ok = elen > 0
    Ex, Ey, Ez = (np.where(eye_ok, e, n) for e, n in ((Ex, Nx), (Ey, Ny), (Ez, Nz)))
    mat = mat_all[covered]
    n_lights = products.shape[1]
    for m_index in np.unique(mat):
        sel = np.flatnonzero(mat == m_index)
        shininess = float(materials[m_index, 0])
        ux, uy, uz = px[sel], py[sel], pz[sel]
        nx, ny, nz, hn = Nx[sel], Ny[sel], Nz[sel], has_n[sel]
        ex, ey, ez = Ex[sel], Ey[sel], Ez[sel]
        r = np.zeros(sel.size, F)
        g = np.zeros(sel.size, F)
        b = np.zeros(sel.size, F)
        for k in range(n_lights):
            lt = lights[k]
            pr = products[m_index, k]
            r += pr[0]
            g += pr[1]
            b += pr[2]
            w = lt[3]
            Lx, Ly, Lz, d = _unit(lt[0] - ux * w, lt[1] - uy * w, lt[2] - uz * w)
            far = d > 0
            Lx, Ly, Lz = np.where(far, Lx, nx), np.where(far, Ly, ny), np.where(far, Lz, nz)
            s = np.ones(sel.size, F) if w == 0 else F(1) / np.maximum(lt[9] + d * lt[10] + d * d * lt[11], F(1e-6))
            if lt[12] != 0:
                cos_phi = -(Lx * lt[4] + Ly * lt[5] + Lz * lt[6])
                s = s * np.where(cos_phi >= lt[7] - F(1e-6), _pow01(np.clip(cos_phi, 0, 1), float(lt[8])), F(0))
            ldotn = Lx * nx + Ly * ny + Lz * nz
            kd = np.clip(ldotn, F(0), F(1))
            hx, hy, hz = Lx + ex, Ly + ey, Lz + ez
            hm = np.maximum(np.abs(hx), np.maximum(np.abs(hy), np.abs(hz)))
            Hx, Hy, Hz, _ = _unit(hx, hy, hz)
            ks = _pow01(np.clip(nx * Hx + ny * Hy + nz * Hz, F(0), F(1)), shininess)
            ks = np.where((ldotn > 0) & (hm > HALF_EPS), ks, F(0))
            s = np.where(hn, s, F(0))
            r += s * (pr[3] * kd + pr[6] * ks)
            g += s * (pr[4] * kd + pr[7] * ks)
            b += s * (pr[5] * kd + pr[8] * ks)
        rows = covered[sel]
        out[rows, 0], out[rows, 1], out[rows, 2] = r, g, b
        out[rows, 3] = materials[m_index, 1]
    return out
