"""Host and device buffers of one OpenCL context: the one place buffers are made.

Three kinds, each with the access it needs by construction:

- inputs (:meth:`DeviceMemory.upload`): READ_ONLY copies or wraps of host arrays;
- intermediates (:meth:`DeviceMemory.intermediate`): READ_WRITE, since one
  kernel writes them and the next reads them;
- results (:meth:`DeviceMemory.result`): WRITE_ONLY, read back with :meth:`DeviceMemory.fetch`.
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl

from .arrays import ArrayPool

_MF = cl.mem_flags


class DeviceMemory:
    """Buffers for kernels on one queue.

    zero_copy: buffers wrap the host arrays (CL_MEM_USE_HOST_PTR) instead of
    copying them in and out: right for a CPU device, which works on host
    memory.  Thread-safe, so a Renderer may be shared by threads.  host: the pool
    (clshade.arrays.ArrayPool) of host arrays of results and of the
    renderer's G-buffers: arrays that nothing refers to any more (a frame
    the caller let go) serve later frames of the same size."""

    def __init__(self, context: cl.Context, queue: cl.CommandQueue, zero_copy: bool):
        self.context = context
        self.queue = queue
        self.zero_copy = bool(zero_copy)
        self.host = ArrayPool()

    def upload(self, array: np.ndarray) -> cl.Buffer:
        """A READ_ONLY buffer holding array (on a zero-copy device, array itself)."""
        array = np.ascontiguousarray(array)
        if array.nbytes == 0:                  # OpenCL has no empty buffers
            array = np.zeros(1, dtype=array.dtype)
        if self.zero_copy:                     # the buffer keeps a reference to the array
            return cl.Buffer(self.context, _MF.READ_ONLY | _MF.USE_HOST_PTR, hostbuf=array)
        return cl.Buffer(self.context, _MF.READ_ONLY | _MF.COPY_HOST_PTR, hostbuf=array)

    def intermediate(self, nbytes: int) -> cl.Buffer:
        """A device buffer that one kernel writes and a later one reads."""
        return cl.Buffer(self.context, _MF.READ_WRITE, size=max(int(nbytes), 1))

    def result(self, shape, dtype, read_write: bool = False) -> tuple[np.ndarray, cl.Buffer]:
        """A host array and the WRITE_ONLY buffer a kernel writes it through
        (on a zero-copy device the same memory; read it with fetch).  The
        array comes from the host pool: uninitialised, every element is for
        the kernels to write.  read_write: READ_WRITE instead, for a later
        kernel that draws on what an earlier one wrote (the outline pass)."""
        array = self.host.empty(shape, dtype)
        access = _MF.READ_WRITE if read_write else _MF.WRITE_ONLY
        if self.zero_copy and array.nbytes:
            return array, cl.Buffer(self.context, access | _MF.USE_HOST_PTR, hostbuf=array)
        return array, cl.Buffer(self.context, access, size=max(int(array.nbytes), 1))

    def fetch(self, array: np.ndarray, buffer: cl.Buffer) -> np.ndarray:
        """array, holding what the queued kernels wrote to buffer (from result)."""
        if array.nbytes == 0:
            return array
        if self.zero_copy:
            # mapping a USE_HOST_PTR buffer synchronises the host array itself
            mapped, _ = cl.enqueue_map_buffer(self.queue, buffer, cl.map_flags.READ, 0, array.shape, array.dtype)
            mapped.base.release(self.queue)
            self.queue.finish()
        else:
            cl.enqueue_copy(self.queue, array, buffer)
        return array
