"""White noise plus a Gaussian process along the depth axis, through celerite2.

``gp``: a Matérn-3/2 term (amplitude ``gp_sigma`` [N], length ``gp_length``
[m]) for slow waves; ``gp_ripple``: plus an SHO term (``ripple_sigma`` [N],
``ripple_period`` [m], ``ripple_q``) for an interference ripple.  The algebra
lives in :class:`bayes_ves.noise.gp_algebra.GPNoise` (O(N), with a fused numba likelihood).
A baseline under an untruncated normal prior is integrated out exactly (a
constant covariance term) and drawn from its conditional posterior afterwards.
Pointwise terms are the sequential conditionals log p(r_i | r at smaller depths).
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.noise.base import NoiseModel
from bayes_ves.noise.gp_algebra import GPNoise, require_celerite2

__all__ = ["GPNoiseModel", "GPRippleNoiseModel"]


class GPNoiseModel(NoiseModel):
    """White noise plus a Matérn-3/2 Gaussian process along the depth."""

    name = "gp"
    parameters = ("sigma", "gp_sigma", "gp_length")
    description = ("the default: white + Matérn-3/2 Gaussian process along the depth (slow waves, drift): "
                   "calibrated on real-like curves, nests white noise, a few seconds a curve (nested Laplace; "
                   "emcee where its checks fail)")
    pointwise_note = "conditional terms log p(r_i | r at smaller depths)"
    compare_note = "Gaussian-process fits enter with conditional pointwise terms log p(r_i | r at smaller depths)"
    better = "noise='gp_ripple'"
    whitens = True
    integrates_baseline = True
    gaussian = True
    scale = "sigma"
    ratios = ("gp_sigma",)
    profiled = "gp_length"
    default_max_steps = 60000
    ripple = False

    def __init__(self, depth, *, offset=None):
        super().__init__(depth, offset=offset)
        self.gp = GPNoise(self.depth, ripple=self.ripple, offset_sd=None if offset is None else offset[1])

    @classmethod
    def check_available(cls):
        require_celerite2()

    def residuals(self, y, f):
        """Residuals (W, N) of the mean forces ``f`` (W, N), relative to the integrated-out baseline's
        prior mean."""
        return y[None, :] - f - (0.0 if self.offset is None else self.offset[0])

    def loglike(self, model, y, v):
        f, inside = model.force(self.depth, v, v["d0"])
        f += v["baseline"][:, None]
        if "tilt" in v:
            f += v["tilt"][:, None] * self.depth[None, :]
        ll = np.full(f.shape[0], -np.inf)
        if np.any(inside):
            sub = {k: a[inside] for k, a in v.items()}
            ll[inside] = self.gp.loglike(self.residuals(y, f[inside]), sub)
        return ll

    def pointwise(self, resid, v):
        return self.gp.pointwise(resid, v)

    def gram(self, X, v):
        if self.offset is not None:
            raise BadValueError("gram() is for a GP noise model without an integrated-out offset")
        return self.gp.gram(X, v)

    def gram_from_table(self, y, v, table):
        if self.offset is not None or self.ripple:
            return None
        return self.gp.basis_gram(y, v, table)

    def whiten(self, resid, v):
        med = {k: np.array([np.median(a)]) for k, a in v.items()}
        return self.gp.innovations(np.asarray(resid)[None, :], med)[0]

    def innovation_sd(self, v):
        return 1.0                                 # whiten's innovations are standardized already

    def draw(self, v, n_rows, rng):
        return self.gp.sample(v, rng)

    def offset_draws(self, resid, v, rng):
        """Draws (or with ``rng=None`` means) of the integrated-out baseline [N] given each row."""
        return self.gp.offset_draws(resid, v, rng)

    def conditional_mean(self, resid, v):
        """The process's conditional mean given the residuals (N,), at one parameter row."""
        return self.gp.conditional_mean(resid, v)

    def start(self, resid, priors):
        """Moment estimates from least-squares residuals.

        White part from successive differences, the rest of the variance to the Matérn term,
        its length from where the residual autocorrelation falls below 1/2; the ripple from the
        periodogram's peak (a tenth of the correlated variance, Q = 10).
        """
        resid = resid - resid.mean()
        order = np.argsort(self.depth, kind="stable")
        r, d = resid[order], self.depth[order]
        h = float(np.median(np.diff(d)))
        var = float(np.dot(r, r) / r.size)
        white = float(np.mean(np.diff(r) ** 2) / 2)
        start = {"sigma": math.sqrt(max(min(white, var), 1e-300))}
        corr = max(var - white, 0.05 * var)
        start["gp_sigma"] = math.sqrt(corr)
        n = r.size
        f = np.fft.rfft(r, 2 * n)
        acf = np.fft.irfft(f * np.conj(f))[:n]
        below = np.flatnonzero(acf[1:] < 0.5 * acf[0]) if acf[0] > 0 else np.array([])
        start["gp_length"] = (1 + int(below[0]) if below.size else n // 4) * h
        if self.ripple:
            spec = np.abs(np.fft.rfft(r)) ** 2
            freq = np.fft.rfftfreq(r.size, d=h)
            k = 1 + int(np.argmax(spec[1:]))
            start["ripple_period"] = 1.0 / freq[k]
            start["ripple_sigma"] = math.sqrt(0.1 * corr)
            start["ripple_q"] = 10.0
        return start


class GPRippleNoiseModel(GPNoiseModel):
    """White noise plus Matérn-3/2 plus an SHO ripple term along the depth."""

    name = "gp_ripple"
    parameters = ("sigma", "gp_sigma", "gp_length", "ripple_sigma", "ripple_period", "ripple_q")
    description = "white + Matérn-3/2 + SHO ripple along the depth (waves and interference)"
    better = None
    ratios = ("gp_sigma", "ripple_sigma")
    ripple = True
