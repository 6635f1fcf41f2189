"""clshade: deferred shading of triangle meshes from Python.

The host rasterizes a G-buffer (numba-compiled); OpenCL kernels (PoCL by default)
do the lighting: one lighting model for flat, Gouraud, Phong and toon shading.

    >>> import clshade
    >>> scene = clshade.Scene([clshade.Object(clshade.Mesh(verts, faces))],
    ...                       [clshade.PointLight((2, 2, 2))],
    ...                       clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
    >>> frame = clshade.Renderer().render(scene, 800, 600, shading="phong")
    >>> frame.save("out.png")
"""
from .errors import (DeviceError, KernelBuildError, NoOpenCLError, PrecisionError,
                     ValidationError)
from .raster import GBuffer
from .frame import Frame
from .render import Renderer
from .settings import PRECISIONS, RASTERIZERS, SHADINGS, SPECULAR_MODELS
from .scene import Camera, Material, Mesh, Object, PointLight, Scene, SpotLight
from .target import Target

__version__ = "0.1.0"

__all__ = [
    "Camera", "DeviceError", "Frame", "GBuffer", "KernelBuildError", "Material", "Mesh",
    "NoOpenCLError", "Object", "PointLight", "PRECISIONS", "PrecisionError", "RASTERIZERS", "Renderer",
    "SHADINGS", "SPECULAR_MODELS", "Scene", "SpotLight", "Target", "ValidationError",
]
