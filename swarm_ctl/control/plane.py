"""Points of the plane as complex numbers z = x + i·y, the core's internal currency.

Why: a planar vector is one value, so the kernels read like the paper's vector
equations. Rotation by 90° clockwise is multiplication by −i, projection onto a unit
direction e is ``(z · conj(e)).real``, and ``abs`` is the Euclidean norm. numba
compiles complex arithmetic to the same float operations as hand-written x/y code.
Conversions are free views for contiguous float64 (N,2) arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.params import FloatArray

ComplexArray = NDArray[np.complexfloating[Any, Any]]


def to_complex(xy: FloatArray) -> ComplexArray:
    """(N,2) float → (N,) complex; a view when the input is contiguous float64."""
    arr = np.ascontiguousarray(xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"expected an (N, 2) array of positions, got shape {arr.shape}")
    z: ComplexArray = arr.view(np.complex128)[:, 0]
    return z


def to_xy(z: ComplexArray) -> FloatArray:
    """(N,) complex → (N,2) float (a view)."""
    xy: FloatArray = np.ascontiguousarray(z, dtype=np.complex128).view(np.float64)
    return xy.reshape(-1, 2)


def point(p: tuple[float, float]) -> complex:
    """A 2-tuple as a Python complex."""
    return complex(p[0], p[1])
