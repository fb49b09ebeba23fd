"""Cholesky solve of a small symmetric positive definite system, for the compiled IK loop.

numba would send ``np.linalg.solve`` to LAPACK, whose per-call cost dominates a 6×6 system;
this loop compiles to a few hundred instructions and allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def cholesky_solve_into(A: np.ndarray, b: np.ndarray, L: np.ndarray, x: np.ndarray) -> bool:
    """Solve ``A x = b`` with ``A = L Lᵀ``; ``L`` is scratch. False if ``A`` is not SPD."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = A[i, j]
            for r in range(j):
                acc -= L[i, r] * L[j, r]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    for i in range(n):
        acc = b[i]
        for r in range(i):
            acc -= L[i, r] * x[r]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for r in range(i + 1, n):
            acc -= L[r, i] * x[r]
        x[i] = acc / L[i, i]
    return True
