"""Arrays on 64-byte boundaries: numpy's SIMD loops over a 256 x 9 map run about 1.6x slower on operands that
straddle cache lines (measured on the 2-core Haswell-class machine: 1.33 against 0.83 us for one subtraction)."""

from __future__ import annotations

import math

import numpy as np

ALIGN = 64  # [bytes] a cache line


def aligned_empty(shape, dtype=float) -> np.ndarray:
    """``np.empty(shape, dtype)`` whose data starts on a cache line (C-contiguous, writeable)."""
    dtype = np.dtype(dtype)
    n = math.prod(shape) if isinstance(shape, tuple) else int(shape)
    raw = np.empty(n * dtype.itemsize + ALIGN, dtype=np.uint8)
    start = -raw.ctypes.data % ALIGN
    return raw[start:start + n * dtype.itemsize].view(dtype).reshape(shape)
