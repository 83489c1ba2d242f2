"""``log(sum(exp(a)))`` without scipy's array-API dispatch.

:func:`scipy.special.logsumexp` spends about 110 us a call on dispatch and type promotion before the arithmetic
(126 us against 15 us here on 300 numbers); the deterministic paths call it some twenty times a white-noise fit
and more on the contact grid's levels, a tenth of the fit.  :func:`log_sum_exp` is the same numbers for the real
float arrays these paths pass, tested against scipy's in ``tests/test_logsum.py``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["log_sum_exp"]


def log_sum_exp(a, axis: int | None = None, b=None, keepdims: bool = False) -> np.ndarray | float:
    """``log(sum(b * exp(a), axis))``, computed about the largest element so that nothing overflows.

    Parameters
    ----------
    a : array_like of float
        Log values (any shape); ``-inf`` contributes nothing, an all ``-inf`` (or empty) slice gives ``-inf``.
    axis : int, optional
        The axis summed over; None sums every element.
    b : array_like of float, optional
        Non-negative weights broadcast against ``a``.
    keepdims : bool
        Keep the summed axis with length one.

    Returns
    -------
    float or ndarray
        A float where every element was summed (``axis=None``, no ``keepdims``), else an array of ``a``'s shape
        without ``axis``.  NaN where ``a`` holds a NaN in the slice, ``+inf`` where it holds ``+inf``.
    """
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        out = np.full(np.sum(a, axis=axis, keepdims=keepdims).shape, -np.inf)
        return float(out) if out.ndim == 0 else out
    top = np.max(a, axis=axis, keepdims=True)
    shift = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e = np.exp(a - shift)
        if b is not None:
            e = e * np.asarray(b, dtype=float)
        out = np.log(np.sum(e, axis=axis, keepdims=True)) + shift
    # a slice whose largest element is +inf or NaN: that element's value (scipy's too)
    out = np.where(np.isfinite(top), out, top)
    if not keepdims:
        out = np.squeeze(out, axis=axis) if axis is not None else out.reshape(())
    return float(out) if out.ndim == 0 else out
