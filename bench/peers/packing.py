"""The flat arrays the bench's numpy and C peers read (their own layout, so
that they stay independent of the library's kernel records).

lights (n, 16) eye space: x y z w | dx dy dz cos_cutoff | exponent kc kl kq |
is_spot range 0 0.  products (n_materials, n, 9): ka*Ia | kd*Id | ks*Is (RGB)
per material and light.  materials (n_materials, 4): shininess alpha 0 0."""
from __future__ import annotations

import numpy as np


def pack(scene):
    """(lights, products, materials) float32 for a scene's lights and materials."""
    materials = tuple(o.material for o in scene.objects)
    view = scene.camera.view
    lights = np.zeros((max(len(scene.lights), 1), 16))
    products = np.zeros((len(materials), max(len(scene.lights), 1), 9))
    for i, light in enumerate(scene.lights):
        lights[i, 0:4] = view @ np.asarray(light.position)
        lights[i, 9:12] = light.attenuation
        if light.kind == "spot":
            d = view[:3, :3] @ np.asarray(light.direction)
            lights[i, 4:7] = d / np.linalg.norm(d)
            lights[i, 7] = light.cos_cutoff
            lights[i, 8] = light.exponent
            lights[i, 12] = 1.0
        for m_index, m in enumerate(materials):
            products[m_index, i, 0:3] = np.multiply(m.ambient[:3], light.ambient[:3])
            products[m_index, i, 3:6] = np.multiply(m.diffuse[:3], light.diffuse[:3])
            products[m_index, i, 6:9] = np.multiply(m.specular[:3], light.specular[:3])
    mats = np.zeros((len(materials), 4))
    for m_index, m in enumerate(materials):
        mats[m_index, 0] = m.shininess
        mats[m_index, 1] = m.diffuse[3]
    return lights.astype(np.float32), products.astype(np.float32), mats.astype(np.float32)
