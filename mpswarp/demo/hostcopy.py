"""Host-memory paths between Warp arrays and OpenGL, where Warp 1.19's own need pinned memory.

Warp moves data between its arrays and OpenGL buffers with :class:`warp.RegisteredGLBuffer`:
CUDA/OpenGL interop for a CUDA device, and otherwise a copy fallback that stages through a
host buffer which ``map()`` allocates with ``pinned=True``. Pinning is a CUDA-driver call, so
on a machine without the driver the first ``map()`` raises ``Failed to allocate ... on device
'cpu'``, and so does ``OpenGLRenderer.get_pixels()``, which reads frames back the same way.

The demo keeps Warp's path for CUDA devices (interop, no host round trip) and, for the CPU
device only, goes around it with the two plain OpenGL calls below: a CPU array is host memory
already, so nothing is lost. ``tests/test_demo.py::test_pinned_workaround_still_needed`` fails
once a Warp release can ``map()`` without the CUDA driver; then this module can go and the CPU
device can use ``RegisteredGLBuffer`` and ``get_pixels()`` like CUDA.
"""

from __future__ import annotations

import ctypes

import numpy as np
import warp as wp


def upload(vbo, array: wp.array) -> None:
    """Copy a CPU Warp array into the start of an OpenGL buffer (``glBufferSubData``)."""
    from pyglet import gl

    if array.device.is_cuda:
        raise ValueError("upload() takes CPU arrays; CUDA arrays go through wp.RegisteredGLBuffer")
    nbytes = array.capacity
    gl.glBindBuffer(gl.GL_ARRAY_BUFFER, vbo)
    gl.glBufferSubData(gl.GL_ARRAY_BUFFER, 0, nbytes, ctypes.c_void_p(array.ptr))
    gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)


def read_pixels(width: int, height: int) -> np.ndarray:
    """The bound framebuffer as an (H, W, 3) uint8 image, top row first (``glReadPixels``)."""
    from pyglet import gl

    image = np.empty((height, width, 3), dtype=np.uint8)
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)  # rows of 3 W bytes, not padded to 4
    gl.glReadPixels(0, 0, width, height, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, image.ctypes.data)
    return image[::-1].copy()  # OpenGL's first row is the bottom one
