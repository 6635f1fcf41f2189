"""What the local pool's fork server imports once, before it forks workers.

clshade.batch starts its local workers from multiprocessing's fork server
where the platform has one: the server is a fresh interpreter (not a fork
of the caller, whose OpenCL context must not be copied), and importing this
module there does, once per calling process, the start-up every worker
would otherwise repeat: the imports (numpy, pyopencl, numba) and loading
the compiled rasterizer's kernels from numba's cache for float32 planes.
Nothing here touches OpenCL: each forked worker starts its own platform
and Renderer.
"""
import numpy as np

from . import batch, raster, raster_compiled, render, scenefile  # noqa: F401 - imported for the workers

raster._warm_up(raster_compiled, np.float32, True)
