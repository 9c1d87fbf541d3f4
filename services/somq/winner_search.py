"""The winner of a probe, fast and exact: argmin_j sum_c s_c (x_c - W_jc)^2 + far_j over the map's rows.

The straightforward distance subtracts the probe from every row (a broadcast over 9-wide rows, the
slowest numpy operation of a learner step). The expanded form

    e_j = ||W_j||^2_s - 2 W_j . (s * x) + far_j        (d_j = e_j + ||x||^2_s)

needs two matrix-vector products and no broadcast. It rounds differently from the straightforward
formula, so it is only trusted when it is unambiguous: when no other row lies within ``tol`` of the
smallest e (``tol`` far above the rounding error of either form), that row is the straightforward
formula's winner too. A near tie, an exact tie or a non-finite minimum returns None, and the caller
computes the straightforward formula: the winner is always the same neuron as before.
"""

from __future__ import annotations

import numpy as np

from khepera.services.somq.aligned import aligned_empty

REL_TOL = 1e-12  # relative band: rounding of a 9-term double sum is about 1e-15 of its terms


class WinnerSearch:
    """Buffers and weights of one weighted squared distance over ``n`` rows of 9 weights.

    ``s`` (9): the weight of each component; ``extra``: a scale added to the tolerance for a reference
    formula that rounds on larger numbers than the normalised weights (see SomQTD's metric in metres).
    """

    def __init__(self, n: int, s: np.ndarray, extra: float = 0.0):
        self.s = np.ascontiguousarray(s, dtype=float)
        self._m2s = -2.0 * self.s  # exact: a power of two
        self._v = np.empty(self.s.size)
        self._sq = aligned_empty((n, self.s.size))
        self._norm = aligned_empty(n)
        self._e = aligned_empty(n)
        self._band = aligned_empty(n, dtype=bool)
        self._extra = float(extra)
        self.xx = 0.0  # ||x||^2_s of the last probe
        self.tol = 0.0  # the band of the last search

    def argmin(self, weights: np.ndarray, probe: np.ndarray, far: np.ndarray | None = None) -> int | None:
        """The row with the smallest distance to ``probe``, or None when the expanded form cannot tell."""
        e, norm, v = self._e, self._norm, self._v
        np.multiply(weights, weights, out=self._sq)
        np.dot(self._sq, self.s, out=norm)
        if far is not None:
            np.add(norm, far, out=norm)
        np.multiply(probe, self._m2s, out=v)
        np.dot(weights, v, out=e)
        np.add(e, norm, out=e)
        self.xx = -0.5 * float(np.dot(v, probe))
        k = int(e.argmin())
        lo = float(e[k])
        if not lo < np.inf:  # no finite distance (every row inactive), or NaN
            return None
        self.tol = REL_TOL * (abs(lo) + 4.0 * self.xx + self._extra + 1.0)
        np.less_equal(e, lo + self.tol, out=self._band)
        return k if np.count_nonzero(self._band) == 1 else None

    def distance(self, k: int) -> float:
        """d_k = e_k + ||x||^2_s of the last search, within ``tol`` of the reference formula's value."""
        return float(self._e[k]) + self.xx
