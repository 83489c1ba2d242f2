"""How a noise model reduces a row of residuals to one number: the contract between the noise models
and the force models' fused kernels.

A likelihood over many points needs, per parameter row, one sum over the residuals
``r = y - baseline - tilt depth - f``: of ``r²`` for white noise, of ``log1p(c r²)`` for Student-t
noise, of the AR(1) innovations for AR(1) noise.  The noise model says which
(:meth:`bayes_ves.noise.base.NoiseModel.reduction`), and for the exact integration over the
amplitudes which form of the columns' moments its Gram matrices need
(:meth:`~bayes_ves.noise.base.NoiseModel.moments_reduction`).  The force model computes the sum
fused with the force in one pass (the force never stored) when the reduction names a kernel
(:attr:`Reduction.kernel`), and otherwise from the residuals with :meth:`Reduction.reduce`: a new
noise model with a reduction of its own works without touching the force models, only slower.

Each reduction is a small frozen object carrying its per-row coefficient (W,); the kernels' integer
switch lives here and in :mod:`bayes_ves.physics._kernels` alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

__all__ = ["AR1Innovations", "Log1pSquares", "Reduction", "Squares"]


@dataclass(frozen=True)
class Reduction:
    """A per-row sum over points of a function of the residuals.

    Parameters
    ----------
    coef : ndarray, shape (W,), optional
        The reduction's coefficient per row (its meaning is the subclass's; zeros when it has none).
    """

    coef: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: The fused kernels' switch for this reduction (:mod:`bayes_ves.physics._kernels`); None: no fused kernel,
    #: the force is computed and :meth:`reduce` applied.
    kernel: ClassVar[int | None] = None
    #: The fused moments kernel computes the columns' moments in this form (Gram matrices from them).
    moments_kernel: ClassVar[bool] = False

    def coefficients(self, n_rows: int) -> np.ndarray:
        """The coefficient as a contiguous float array (n_rows,) (zeros when the reduction has none)."""
        c = np.asarray(self.coef, dtype=float)
        if c.size == 0:
            return np.zeros(n_rows)
        return np.ascontiguousarray(np.broadcast_to(c, (n_rows,)), dtype=float)

    def reduce(self, r: np.ndarray) -> np.ndarray:
        """Row sums (W,) of the reduction of residuals ``r`` (W, N) [N], in stored order."""
        raise NotImplementedError


@dataclass(frozen=True)
class Squares(Reduction):
    """``sum_j r_j²`` (white noise)."""

    kernel: ClassVar[int | None] = 0
    moments_kernel: ClassVar[bool] = True

    def reduce(self, r):
        return np.einsum("ij,ij->i", r, r)


@dataclass(frozen=True)
class Log1pSquares(Reduction):
    """``sum_j log1p(c r_j²)`` with ``c = coef`` [1/N²] (Student-t noise: ``c = 1 / (nu sigma²)``)."""

    kernel: ClassVar[int | None] = 1

    def reduce(self, r):
        return np.sum(np.log1p(self.coefficients(r.shape[0])[:, None] * r * r), axis=1)


@dataclass(frozen=True)
class AR1Innovations(Reduction):
    """``(1 - rho²) r_0² + sum_{j>0} (r_j - rho r_{j-1})²`` with ``rho = coef`` (AR(1) noise, stored order)."""

    kernel: ClassVar[int | None] = 2
    moments_kernel: ClassVar[bool] = True

    def reduce(self, r):
        rho = self.coefficients(r.shape[0])
        e = r[:, 1:] - rho[:, None] * r[:, :-1]
        return (1.0 - rho**2) * r[:, 0] ** 2 + np.einsum("ij,ij->i", e, e)
