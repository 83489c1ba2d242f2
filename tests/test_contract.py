"""The contract matrix: every indenter x every noise model x every force model that applies.

Generated from the registries (:data:`bayes_ves.models.FORCE_MODELS`,
:data:`bayes_ves.noise.NOISE_MODELS`), so a new model is tested without a new
test.  Each combination goes the whole way a user goes: fit -> summary ->
netCDF -> load_result -> plot_fit / plot_corner / plot_trace -> compare ->
pool (two groups of two) -> fit_many -> the command line.  The runs are short
(plumbing); recovery - the truth inside the 90 % intervals of T0 and K_A - is
asserted for every indenter with Gaussian noise on curves from the exact solver.
"""

import concurrent.futures as cf
import warnings
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves import plots
from bayes_ves.batch.folder import read_manifest
from bayes_ves.batch.run import fit_many
from bayes_ves.cli import main
from bayes_ves.curves.text import save_text
from bayes_ves.errors import ConvergenceWarning
from bayes_ves.models import FORCE_MODELS, force_model
from bayes_ves.noise import NOISE_MODELS, NoiseModel
from bayes_ves.physics.reductions import Reduction
from bayes_ves.population.pooling import pool
from bayes_ves.priors.parameters import PARAMETERS
from bayes_ves.results.compare import compare
from bayes_ves.results.result import load_result

INDENTERS = {"cone18": bv.Cone(18.0), "cone60": bv.Cone(60.0), "sphere": bv.Sphere(5e-6), "plate": bv.FlatPlate()}
#: the command line's words for each indenter
CLI_INDENTER = {"cone18": ["--half-angle", "18"], "cone60": ["--half-angle", "60"], "sphere": ["--sphere", "5um"],
                "plate": ["--plate"]}
RADIUS = 10e-6
COMBOS = [(ind, noise, model) for ind in INDENTERS for noise in NOISE_MODELS for model in FORCE_MODELS
          if FORCE_MODELS[model].applies_to(INDENTERS[ind])]
SHORT = {"max_steps": 100, "check_every": 100, "max_draws": 200, "n_predictive": 40}


def _curve(ind, seed=0, n=80):
    return bv.simulate_curve(T0=5e-4, K_A=0.1, radius=RADIUS, indenter=INDENTERS[ind], n_points=n,
                             max_depth_m=1.5e-6, pre_contact_m=0.4e-6, noise_sd=20e-12, rng=seed)


def _fit(curve, noise, model, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return bv.fit(curve, radius=RADIUS, indenter=curve.indenter, noise=noise, model=model, seed=1,
                      **{**SHORT, **kw})


_CACHE = {}


def _cached_fit(ind, noise, model):
    key = (ind, noise, model)
    if key not in _CACHE:
        _CACHE[key] = _fit(_curve(ind), noise, model)
    return _CACHE[key]


def test_the_matrix_covers_every_registered_model():
    assert {n for _, n, _ in COMBOS} == set(NOISE_MODELS)
    assert {m for _, _, m in COMBOS} == set(FORCE_MODELS)
    assert {i for i, _, _ in COMBOS} == set(INDENTERS)
    # the Hertz model has no flat-plate counterpart; the tension model takes every indenter
    assert ("plate", "gaussian", "hertz") not in COMBOS and ("plate", "gaussian", "tension") in COMBOS


@pytest.mark.parametrize(("ind", "noise", "model"), COMBOS, ids=["-".join(c) for c in COMBOS])
def test_contract(ind, noise, model, tmp_path):
    _the_whole_way(ind, noise, model, tmp_path)


@dataclass(frozen=True)
class AbsoluteSum(Reduction):
    """``sum |r|``: a reduction without a fused kernel (the force models compute the force, then reduce)."""

    def reduce(self, r):
        return np.sum(np.abs(r), axis=1)


class LaplaceNoise(NoiseModel):
    """A noise model defined here only: Laplace (double-exponential) errors of scale ``sigma``."""

    name = "laplace_contract"
    parameters = ("sigma",)
    description = "Laplace noise (the contract test's own model)"

    def reduction(self, v):
        return AbsoluteSum()

    def loglike(self, model, y, v):
        s, inside = model.residual_sums(self.depth, y, v, v["baseline"], tilt=v.get("tilt"),
                                        reduction=self.reduction(v))
        ll = -s / v["sigma"] - self.n * np.log(2.0 * v["sigma"])
        ll[~inside] = -np.inf
        return ll

    def pointwise(self, resid, v):
        sigma = v["sigma"][:, None]
        return -np.abs(resid) / sigma - np.log(2.0 * sigma)

    def draw(self, v, n_rows, rng):
        return v["sigma"][:, None] * rng.laplace(size=(n_rows, self.n))


@pytest.mark.parametrize("model", sorted(FORCE_MODELS))
def test_a_noise_model_defined_outside_the_package_runs_the_whole_way(model, tmp_path, monkeypatch):
    """A noise model is one class and one registry line: defined here, with a reduction the force
    models have no kernel for, it goes fit -> file -> plots -> compare -> pool -> batch -> CLI."""
    monkeypatch.setitem(NOISE_MODELS, LaplaceNoise.name, LaplaceNoise)
    r = _the_whole_way("cone18", LaplaceNoise.name, model, tmp_path)
    # the likelihood is the Laplace one: the fused and the numpy sums of the white model agree, and this
    # model's sum is that of |r| of the force model's own force
    v = {k: np.array([float(np.median(r.samples(k)))]) for k in r.summary.index}
    v.setdefault("radius", np.array([RADIUS]))
    fm = force_model(model, INDENTERS["cone18"])
    curve = _curve("cone18")
    f, _ = fm.force(curve.depth, v, v["d0"])
    resid = curve.force[None, :] - v["baseline"][:, None] - v["tilt"][:, None] * curve.depth[None, :] - f
    s, _ = fm.residual_sums(curve.depth, curve.force, v, v["baseline"], tilt=v["tilt"], reduction=AbsoluteSum())
    assert s[0] == pytest.approx(np.sum(np.abs(resid)), rel=1e-9)
    white, _ = fm.residual_sums(curve.depth, curve.force, v, v["baseline"], tilt=v["tilt"])
    assert white[0] == pytest.approx(np.sum(resid**2), rel=1e-9)


def _the_whole_way(ind, noise, model, tmp_path):
    curve = _curve(ind)
    r = _cached_fit(ind, noise, model)
    fm, nm = FORCE_MODELS[model], NOISE_MODELS[noise]
    # summary: every parameter the two models declare (radius fixed here), in SI units from the table
    expect = set(fm.parameters_for(INDENTERS[ind])) - {"radius", "half_angle_deg"} | set(nm.parameters)
    expect |= {"baseline", "tilt"}
    assert set(r.summary.index) == expect
    for name, row in r.summary.iterrows():
        assert row["unit"] == PARAMETERS[name].unit
        assert row["q05"] <= row["mean"] <= row["q95"]
    text = r.format_summary()
    for amp in fm.amplitudes:
        assert amp in text
    assert r.settings["force_model"]["name"] == model and r.settings["noise"] == noise
    # file round trip
    path = r.to_netcdf(tmp_path / "r.nc")
    back = load_result(path)
    np.testing.assert_array_equal(back.summary.values, r.summary.values)
    assert back.settings == r.settings and back.priors == r.priors
    # plots on the loaded result
    for f in (plots.plot_fit, plots.plot_corner, plots.plot_trace):
        fig = f(back)
        assert fig.axes
        plt.close(fig)
    # compare with the Gaussian-noise fit of the same force model and curve
    other = _cached_fit(ind, "gaussian", model) if noise != "gaussian" else _cached_fit(ind, "student", model)
    table = compare({f"{model}/{noise}": back, "other": other})
    assert set(table.index) == {f"{model}/{noise}", "other"}
    assert table.loc[f"{model}/{noise}", "note"] == nm.pointwise_note
    # pool: two groups of two (tension only: pooling is over T0 and K_A); the same fit on purpose (duplicates="pool")
    if model == "tension":
        pooled = pool([r, back, r, back], ["a", "a", "b", "b"], steps=100, seed=0, duplicates="pool")
        assert list(pooled.groups) == ["a", "b"] and len(pooled.comparison) == 2
    # fit_many on a thread (no pickling of the test's state), then the CLI on the same curve
    rows = fit_many([curve], out_dir=tmp_path / "batch", executor=cf.ThreadPoolExecutor(1), progress=False,
                    radius=RADIUS, indenter=INDENTERS[ind], noise=noise, model=model, **SHORT)
    assert rows[0]["status"].startswith("done"), rows[0]
    assert load_result(tmp_path / "batch" / f"{rows[0]['name']}.nc").settings["noise"] == noise
    assert read_manifest(tmp_path / "batch" / "manifest.csv")[0]["status"].startswith("done")
    csv = save_text(curve, tmp_path / "curve.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        code = main(["fit", str(csv), "--radius", "10um", *CLI_INDENTER[ind], "--noise", noise, "--model", model,
                     "--max-steps", "100", "--no-plots", "--out", str(tmp_path / "cli")])
    assert code == 0
    assert load_result(tmp_path / "cli" / "curve.nc").settings["force_model"]["name"] == model
    return r


@pytest.mark.parametrize("ind", sorted(INDENTERS))
def test_joint_pooling_rebuilds_every_indenters_posterior(ind):
    """The joint mode rebuilds each vesicle's log-posterior from its result's records."""
    r = _cached_fit(ind, "gaussian", "tension")
    pooled = pool([r, r, r, r], ["a", "a", "b", "b"], method="joint", steps=100, seed=0, duplicates="pool")
    assert len(pooled.comparison) == 2


@pytest.mark.parametrize("noise", sorted(NOISE_MODELS))
def test_joint_pooling_rebuilds_every_noise_models_posterior(noise):
    r = _cached_fit("cone18", noise, "tension")
    pooled = pool([r, r, r, r], ["a", "a", "b", "b"], method="joint", steps=100, seed=0, duplicates="pool")
    assert len(pooled.comparison) == 2


@pytest.mark.parametrize("ind", sorted(INDENTERS))
def test_recovery_every_indenter(ind):
    """Converged Gaussian-noise fits of curves from the exact solver cover the truth (90 % intervals)."""
    truth = {"T0": 5e-4, "K_A": 0.1}
    curve = bv.simulate_curve(**truth, radius=RADIUS, indenter=INDENTERS[ind], n_points=400, max_depth_m=3e-6,
                              noise_sd=10e-12, d0=50e-9, rng=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        r = bv.fit(curve, radius=RADIUS, indenter=INDENTERS[ind], seed=2)
    assert r.diagnostics["converged"]
    for name, value in truth.items():
        row = r.summary.loc[name]
        assert row["q05"] <= value <= row["q95"], f"{ind}: {name} = {value} not in [{row['q05']}, {row['q95']}]"
