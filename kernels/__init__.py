"""Warp kernels of mpswarp: the explicit MPS passes, the neighbour grids and the checks.

Shipped inside the wheel as ``mpswarp.kernels``. Everything here is device code or its thin
launch glue; the host-side model, solver and scene handling live in :mod:`mpswarp`.
"""
