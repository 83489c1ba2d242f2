"""The noise-model interface: what a model of the residuals declares.

A noise model, bound to one curve's depth axis, gives

* ``parameters``: its parameters (every one in :data:`bayes_ves.priors.parameters.PARAMETERS`,
  whose default priors it uses);
* :meth:`NoiseModel.loglike`: the vectorized log-likelihood of parameter rows;
* :meth:`NoiseModel.reduction` and :meth:`NoiseModel.moments_reduction`: the sums over the residuals
  (and the form of the columns' moments) that it needs from the force model
  (:mod:`bayes_ves.physics.reductions`), which fuses them with the force where a kernel exists;
* :meth:`NoiseModel.pointwise`: pointwise terms for LOO, and ``pointwise_note``,
  what :func:`bayes_ves.results.compare.compare` must say about them when they are
  conditional rather than independent;
* :meth:`NoiseModel.whiten`: the residuals the model says are white (innovations);
* :meth:`NoiseModel.draw`: predictive noise draws;
* :meth:`NoiseModel.gram` (Gaussian models, ``gaussian = True``): the quadratic forms the
  exact integration over the amplitudes needs (:mod:`bayes_ves.inference.marginal`);
* :meth:`NoiseModel.start`: moment estimates of its parameters from least-squares residuals;
* ``better``: the richer model the checks recommend when the whitened residuals
  are still structured.

Parameter values come as a dict name -> array (W,) in SI units.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from bayes_ves.errors import BadValueError
from bayes_ves.physics.reductions import Reduction

__all__ = ["LOG_SQRT_2PI", "NoiseModel"]

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class NoiseModel:
    """Base class of noise models (see the module docstring).

    Parameters
    ----------
    depth : ndarray, shape (N,)
        The curve's depth axis [m] in stored (acquisition) order.
    offset : (float, float), optional
        For models that integrate a normal-prior baseline out of the likelihood
        (``integrates_baseline``): its prior mean and sd [N].
    """

    #: Registry key (``fit(..., noise=name)``).
    name: ClassVar[str] = ""
    #: Its parameters, white-noise sd first.
    parameters: ClassVar[tuple[str, ...]] = ("sigma",)
    #: One line for listings.
    description: ClassVar[str] = ""
    #: What compare() says of the pointwise terms ("" when they are independent).
    pointwise_note: ClassVar[str] = ""
    #: The sentence the compare command prints about such fits ("" when nothing needs saying).
    compare_note: ClassVar[str] = ""
    #: The model the checks recommend when whitened residuals are still structured (None: the richest).
    better: ClassVar[str | None] = None
    #: The whitened residuals are innovations (one-step-ahead), not plain residuals.
    whitens: ClassVar[bool] = False
    #: A normal-prior baseline can be integrated out of the likelihood exactly.
    integrates_baseline: ClassVar[bool] = False
    #: Default cap on sampler steps (slow-mixing models get more).
    default_max_steps: ClassVar[int] = 20000
    #: Optional dependency the model needs, as a pip extra (None: none).
    extra: ClassVar[str | None] = None
    #: The likelihood is Gaussian in the force (:meth:`gram` exists): the amplitudes and the
    #: baseline can be integrated out exactly (:mod:`bayes_ves.inference.marginal`).
    gaussian: ClassVar[bool] = False

    def __init__(self, depth: np.ndarray, *, offset: tuple[float, float] | None = None) -> None:
        if offset is not None and not self.integrates_baseline:
            raise BadValueError(f"noise={self.name!r} does not integrate a baseline out")
        self.depth = np.ascontiguousarray(depth, dtype=float)
        self.n = self.depth.size
        self.offset = offset

    @classmethod
    def check_available(cls) -> None:
        """Raise a ValueError saying how to install a missing optional dependency."""

    def loglike(self, model, y: np.ndarray, v: dict) -> np.ndarray:
        """Summed log-likelihood (W,) of the data ``y`` (N,) under force ``model`` at rows ``v``;
        ``-inf`` outside the model's domain.  ``v["baseline"]`` is the offset (zeros if absent),
        ``v["tilt"]`` [N/m], when present, the baseline's slope along the depth axis."""
        raise NotImplementedError

    def pointwise(self, resid: np.ndarray, v: dict) -> np.ndarray:
        """Pointwise log-likelihood terms (W, N) of residuals ``resid`` (W, N) [N]."""
        raise NotImplementedError

    def whiten(self, resid: np.ndarray, v: dict) -> np.ndarray:
        """The residuals (N,) -> what the model says is white noise (for the checks); ``v`` one row."""
        return np.asarray(resid, dtype=float)

    def innovation_sd(self, v: dict) -> float | None:
        """The sd [N] of :meth:`whiten`'s output at the parameter row ``v`` (one row): divided by it, the
        one-step-ahead prediction errors are iid N(0, 1) where the model holds (the coverage check's band,
        :mod:`bayes_ves.inference.checks`).  None where the model's one-step predictive is not normal: the check
        then takes the band of the posterior predictive's replicated data."""
        return None

    def draw(self, v: dict, n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """Predictive noise draws (W, N) [N], one row per parameter row: a new array, which the caller may
        change in place."""
        raise NotImplementedError

    def gram(self, X: np.ndarray, v: dict) -> tuple[np.ndarray, np.ndarray]:
        """For Gaussian models: ``X[w]ᵀ C_w⁻¹ X[w]`` (W, M, M) and ``log|C_w|`` (W,) for columns
        X (W, N, M) [N] in stored order, C_w the noise covariance of row w of ``v``."""
        raise NotImplementedError(f"noise={self.name!r} is not Gaussian in the force")

    #: The parameter that scales the whole noise covariance, ``C = s² C₁`` (None: no such scale).  The
    #: deterministic path (:mod:`bayes_ves.inference.quadrature`) integrates it out analytically under its
    #: log-uniform prior and draws it afterwards.
    scale: ClassVar[str | None] = None
    #: Amplitudes of further covariance terms, written there as ratios to the scale (their log10 is
    #: the variable; the joint prior of the scale and each amplitude is kept exactly).
    ratios: ClassVar[tuple[str, ...]] = ()
    #: A shape parameter (sampled in log10) that the deterministic path integrates over on nodes, each with
    #: the others' conditional Laplace approximation (nested Laplace,
    #: :func:`bayes_ves.inference.quadrature.posterior`), rather than by importance sampling from one
    #: Laplace approximation: the Gaussian process's length, whose posterior runs along a ridge with the
    #: amplitude into the curve's span (None: none).
    profiled: ClassVar[str | None] = None
    #: The contact offset's posterior is rough at a fraction of its sd, so the deterministic path's grid in whitened
    #: coordinates cannot converge and is not tried: the contact grid runs where :attr:`quadratic` allows it, the
    #: profile sampler (whose weights correct the roughness) otherwise.
    rough_contact: ClassVar[bool] = False
    #: A parameter in which the columns' moments (:meth:`moments_reduction`) are a quadratic at a fixed geometry
    #: (AR(1)'s rho): three passes over the curve give them at any value, and a grid over the contact offset and
    #: it (:mod:`bayes_ves.inference.contact_grid`) costs a pass per contact offset, not per node (None: none).
    quadratic: ClassVar[str | None] = None
    #: Its correlation follows the points' stored order, not their depths (AR(1): neighbours in the array); a fit
    #: warns of a curve whose stored order is far from its depth order.
    ordered: ClassVar[bool] = False

    def unit_scale(self, v: dict, ratios: dict[str, np.ndarray]) -> dict:
        """The rows ``v`` at unit scale: the scale set to 1 and each of :attr:`ratios` to its ratio
        (W,), so that :meth:`gram` gives ``Xᵀ C₁⁻¹ X`` and ``log|C₁|``; with ``C = s² C₁``,
        ``Xᵀ C⁻¹ X = Xᵀ C₁⁻¹ X / s²`` and ``log|C| = log|C₁| + 2 N log s``."""
        if self.scale is None:
            raise BadValueError(f"noise={self.name!r} has no overall scale to integrate out")
        n_rows = v["d0"].shape[0]
        return {**v, self.scale: np.ones(n_rows), **{name: np.asarray(ratios[name], dtype=float)
                                                     for name in self.ratios}}

    def scaled(self, v: dict, scale: np.ndarray) -> dict:
        """The physical rows from unit-scale rows ``v`` (ratios in :attr:`ratios`) and the scale (W,)."""
        scale = np.asarray(scale, dtype=float)
        return {**v, self.scale: scale, **{name: v[name] * scale for name in self.ratios}}

    def reduction(self, v: dict) -> Reduction | None:
        """The reduction of the residuals its likelihood needs at rows ``v`` (:mod:`bayes_ves.physics.reductions`):
        the force model sums it over the points, fused with the force where the reduction has a
        kernel.  None: the likelihood reads the forces itself (:meth:`loglike` is then its own)."""
        return None

    def moments_reduction(self, v: dict) -> Reduction | None:
        """The form of the columns' moments that :meth:`gram_from_moments` takes (None: no such fast
        path; the Gram matrices then come from :meth:`gram` of the columns)."""
        return None

    def gram_from_moments(self, M: np.ndarray, v: dict) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`gram` from the force model's moments (W, M, M) of the columns in the form of
        :meth:`moments_reduction`."""
        raise NotImplementedError

    def gram_from_table(self, y: np.ndarray, v: dict, table: tuple):
        """Optional fast path: :meth:`gram` of the columns (y, G, H, 1, depth) with the basis computed
        inside a fused kernel from the forward model's ``table``
        (:meth:`bayes_ves.physics.forward.ForwardModel.basis_table`); None when this model has none."""
        return None

    def start(self, resid: np.ndarray, priors) -> dict[str, float]:
        """Start values of the parameters from least-squares residuals (N,) [N] in stored order,
        inside ``priors`` (:class:`bayes_ves.priors.collection.Priors`)."""
        return {"sigma": math.sqrt(max(float(np.mean(resid**2)), 1e-300))}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n={self.n})"
