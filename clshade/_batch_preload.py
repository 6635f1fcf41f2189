"""What the local pool's fork server imports once, before it forks workers.

clshade.batch starts its local workers from multiprocessing's fork server
where the platform has one: the server is a fresh interpreter (not a fork
of the caller, whose OpenCL context must not be copied), and importing this
module there does, once per calling process, the start-up every worker
would otherwise repeat: the imports (numpy, pyopencl, numba) and loading
the compiled rasterizer's kernels from numba's cache for float32 planes.
Nothing here touches OpenCL: each forked worker starts its own platform
and Renderer.  The kernels are made through raster._compiled_backend,
which the workers then find ready; where numba cannot compile, it warns
once (on the caller's stderr, which the fork server shares) and the
workers use the numpy rasterizer, as a spawned worker would.
"""
import numpy as np

from . import batch, raster, render, scenefile  # noqa: F401 - imported for the workers

for _attributes in (False, True):      # the deferred attributes and the full G-buffer
    raster._compiled_backend(np.float32, _attributes)
