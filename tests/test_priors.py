"""Prior densities: normalisation, the log10 Jacobian, sampling, records."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from bayes_ves.inference.default_priors import default_priors
from bayes_ves.priors.collection import Fixed, LogUniform, Normal, Priors, Uniform, prior_from_dict


@pytest.mark.parametrize("prior", [Uniform(-2e-7, 3e-7), LogUniform(1e-4, 1e-1), Normal(1e-5, 1e-6),
                                   Normal(18.0, 3.0, lo=10.0, hi=40.0)], ids=repr)
def test_normalised_and_sampled_inside(prior):
    lo = prior.lo if math.isfinite(prior.lo) else prior.mu - 12 * prior.sd
    hi = prior.hi if math.isfinite(prior.hi) else prior.mu + 12 * prior.sd
    scale = hi - lo
    total, _ = quad(lambda t: float(np.exp(prior.logpdf(lo + t * scale))) * scale, 0, 1, limit=200,
                    points=[0.5] if isinstance(prior, Normal) else None)
    assert total == pytest.approx(1.0, rel=1e-6)
    s = prior.sample(np.random.default_rng(0), 5000)
    assert np.all(np.isfinite(prior.logpdf(s)))
    if math.isfinite(prior.hi):
        assert float(prior.logpdf(np.array([hi + scale]))[0]) == -np.inf
    assert prior_from_dict(prior.to_dict()) == prior


@pytest.mark.parametrize("prior", [LogUniform(1e-4, 1e-1), Normal(1e-3, 2e-4, lo=1e-5, hi=1.0)], ids=repr)
def test_log10_density_integrates_to_one(prior):
    lo, hi = math.log10(max(prior.lo, 1e-12)), math.log10(prior.hi)
    total, _ = quad(lambda z: float(np.exp(prior.logpdf_log10(np.array([z]))[0])), lo, hi, limit=200)
    assert total == pytest.approx(1.0, rel=1e-6)


def test_bad_priors():
    with pytest.raises(ValueError, match="lo < hi"):
        Uniform(1.0, 0.0)
    with pytest.raises(ValueError, match="0 < lo"):
        LogUniform(0.0, 1.0)
    with pytest.raises(ValueError, match="sd > 0"):
        Normal(0.0, -1.0)
    with pytest.raises(ValueError, match="unknown prior kind"):
        prior_from_dict({"kind": "Cauchy"})


def test_defaults_and_record():
    p = default_priors(6.5e-6, radius=11.4e-6, noise="gaussian")
    assert p.radius == Fixed(11.4e-6) and p.half_angle_deg == Fixed(18.0)
    assert p.d0 == Uniform(-0.65e-6, 0.65e-6)
    assert default_priors(1e-6, radius=None, noise="gaussian").radius == LogUniform(2e-6, 50e-6)
    q = default_priors(1e-6, radius=1e-5, radius_sd=5e-7, half_angle_sd_deg=2.0, student_t=True)
    assert isinstance(q.radius, Normal) and isinstance(q.half_angle_deg, Normal) and q.nu is not None
    assert Priors.from_dict(q.to_dict()) == q
