"""Fused evaluation kernels for the forward model (optional numba).

The numpy evaluation in :mod:`bayes_ves.forward` makes some 25 whole-array
passes per call and is memory-bound.  With numba installed
(``pip install bayes_ves[fast]``) the same arithmetic - the depth ratio, one
log, eight gathers, two cubic polynomials - runs in one fused loop, about 3x
faster.  Both paths are tested against each other; set ``BAYES_VES_NO_NUMBA=1``
to force the numpy path.
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["HAVE_NUMBA", "force_angle_rows", "force_rows"]

HAVE_NUMBA = False
force_rows = None
force_angle_rows = None

if os.environ.get("BAYES_VES_NO_NUMBA", "") in ("", "0"):
    try:
        import numba
    except ImportError:  # pragma: no cover - depends on the environment
        numba = None
    if numba is not None:
        HAVE_NUMBA = True

        @numba.njit(cache=True, inline="always")
        def _locate(u, u0, inv1, u_s, n1, inv2, n_int):  # pragma: no cover - compiled
            if u < u_s:
                s = (u - u0) * inv1
            else:
                s = n1 + (u - u_s) * inv2
            if s < 0.0:
                return 0, 0.0              # below X_MIN: interval 0 is constant
            i = int(s)
            if i > n_int - 1:
                i = n_int - 1
            return i, s - i

        @numba.njit(cache=True)
        def force_rows(depth, shift, invr, a, b, coef, u0, inv1, u_s, n1, inv2, out):  # pragma: no cover
            """out[w, j] = x (a[w] G/x + b[w] x² H/x³), x = (depth[., j] - shift[w]) invr[w]; 0 for x <= 0.

            ``depth`` has one row, or one per output row.
            """
            W, N = out.shape
            one = depth.shape[0] == 1
            n_int = coef.shape[1]
            for w in range(W):
                dw = 0 if one else w
                sw, rw, aw, bw = shift[w], invr[w], a[w], b[w]
                for j in range(N):
                    x = (depth[dw, j] - sw) * rw
                    if x <= 0.0:
                        out[w, j] = 0.0
                        continue
                    i, t = _locate(math.log(x), u0, inv1, u_s, n1, inv2, n_int)
                    g = ((coef[3, i] * t + coef[2, i]) * t + coef[1, i]) * t + coef[0, i]
                    h = ((coef[7, i] * t + coef[6, i]) * t + coef[5, i]) * t + coef[4, i]
                    out[w, j] = x * (aw * g + bw * x * x * h)

        @numba.njit(cache=True)
        def force_angle_rows(depth, shift, invr, a, b, nodes, k, wts, u0, inv1, u_s, n1, inv2, out):  # pragma: no cover
            """As force_rows, with coefficients mixed per row from angle nodes k[w]..k[w]+3.

            The mixed coefficients of the last interval are kept: depths along a
            curve are ordered, so most points reuse them.
            """
            W, N = out.shape
            one = depth.shape[0] == 1
            n_int = nodes.shape[2]
            c = np.empty(8)
            for w in range(W):
                dw = 0 if one else w
                sw, rw, aw, bw = shift[w], invr[w], a[w], b[w]
                kw = k[w]
                w0, w1, w2, w3 = wts[0, w], wts[1, w], wts[2, w], wts[3, w]
                last = -1
                for j in range(N):
                    x = (depth[dw, j] - sw) * rw
                    if x <= 0.0:
                        out[w, j] = 0.0
                        continue
                    i, t = _locate(math.log(x), u0, inv1, u_s, n1, inv2, n_int)
                    if i != last:
                        for r in range(8):
                            c[r] = (w0 * nodes[kw, r, i] + w1 * nodes[kw + 1, r, i]
                                    + w2 * nodes[kw + 2, r, i] + w3 * nodes[kw + 3, r, i])
                        last = i
                    g = ((c[3] * t + c[2]) * t + c[1]) * t + c[0]
                    h = ((c[7] * t + c[6]) * t + c[5]) * t + c[4]
                    out[w, j] = x * (aw * g + bw * x * x * h)
