"""The MCMC engine: its convergence rule, stuck walkers, and a chain that cannot be judged."""

import numpy as np
import pytest

from bayes_ves.inference import engine


def _gauss(X):
    X = np.atleast_2d(X)
    return -0.5 * np.sum(X**2, axis=1)


def test_converges_on_a_gaussian_and_reports_its_rule():
    rng = np.random.default_rng(0)
    p0 = engine.place_walkers(_gauss, np.zeros(3), np.full(3, 0.1), 16, rng)
    run = engine.run(_gauss, p0, seed=1, rule=engine.Rule(max_steps=20000))
    assert run.converged and run.failed == ""
    tau = np.max(run.tau)
    assert run.n_steps >= 50 * tau and run.rhat <= 1.01 and run.ess >= 400
    assert run.burn == int(np.ceil(2 * tau)) and run.thin == max(1, int(0.5 * np.min(run.tau)))
    post = run.posterior().reshape(-1, 3)
    assert np.all(np.abs(post.mean(axis=0)) < 0.1) and np.all(np.abs(post.std(axis=0) - 1) < 0.1)


def test_stuck_walkers_are_repaired_and_never_crash_the_check():
    """A walker set that stopped moving (a log-probability with a trap): tau is NaN for a frozen
    parameter - reported as 'not converged', never 'cannot convert float NaN to integer'."""
    rng = np.random.default_rng(1)
    p0 = rng.normal(0, 0.1, (8, 2))

    def trap(X):
        X = np.atleast_2d(X)
        # support: only the starting points - every proposal is refused, no walker ever moves
        ok = np.any(np.all(np.isclose(X[:, None, :], p0[None], rtol=0, atol=1e-12), axis=2), axis=1)
        return np.where(ok, -0.5 * np.sum(X**2, axis=1), -np.inf)

    run = engine.run(trap, p0, seed=2, rule=engine.Rule(max_steps=600, check_every=100))
    assert not run.converged
    assert not np.all(np.isfinite(run.tau)) and not run.repairs        # all stuck: nothing to copy from
    assert "could not be estimated" in run.failed
    d = run.diagnostics(["x", "y"])
    assert d["tau"]["x"] is None and d["converged"] is False


def test_a_walker_stuck_alone_is_moved_onto_a_moving_one():
    def sticky(X):
        X = np.atleast_2d(X)
        lp = -0.5 * np.sum(X**2, axis=1)
        # a narrow spike far out: a walker started there never leaves (every move out loses 1e6)
        return np.where(np.all(np.abs(X - 8.0) < 1e-9, axis=1), lp + 1e6, lp)

    rng = np.random.default_rng(2)
    p0 = rng.normal(0, 0.5, (12, 2))
    p0[3] = 8.0
    run = engine.run(sticky, p0, seed=3, rule=engine.Rule(max_steps=3000, check_every=100))
    assert run.repairs and run.repairs[0][1] == 1
    assert run.burn >= run.repairs[-1][0]              # everything before the repair is burn-in
    assert np.all(np.abs(run.posterior()[:, 3]) < 6)


def test_place_walkers_shrinks_into_the_support():
    def box(X):
        X = np.atleast_2d(X)
        return np.where(np.all(np.abs(X) < 0.01, axis=1), 0.0, -np.inf)

    p0 = engine.place_walkers(box, np.zeros(2), np.full(2, 1.0), 10, np.random.default_rng(0))
    assert np.all(np.abs(p0) < 0.01)
    with pytest.raises(RuntimeError, match="could not place"):
        engine.place_walkers(lambda X: np.full(len(np.atleast_2d(X)), -np.inf), np.zeros(2), np.ones(2), 4,
                             np.random.default_rng(0), tries=3)


def test_blobs_follow_the_walkers_through_moves_and_repairs():
    """With ``blobs=K`` the chain keeps what the log-probability returned beside it, at every stored
    position - also after a stuck-walker repair copies a walker - and ``accept`` receives the blobs of
    the chain it judges."""
    def sticky(X):
        X = np.atleast_2d(X)
        lp = -0.5 * np.sum(X**2, axis=1)
        lp = np.where(np.all(np.abs(X - 8.0) < 1e-9, axis=1), lp + 1e6, lp)
        return lp, np.column_stack([X[:, 0] + 2 * X[:, 1], X[:, 0] * X[:, 1], lp])

    seen = []

    def accept(post, n, blobs):
        seen.append((post.shape, None if blobs is None else blobs.shape))
        np.testing.assert_allclose(blobs[..., 0], post[..., 0] + 2 * post[..., 1])
        return ""

    rng = np.random.default_rng(2)
    p0 = rng.normal(0, 0.5, (12, 2))
    p0[3] = 8.0
    run = engine.run(sticky, p0, seed=3, rule=engine.Rule(max_steps=3000, check_every=100), blobs=3,
                     accept=accept)
    assert run.repairs
    s, b = run.samples, run.blobs
    assert b.shape == (*s.shape[:2], 3)
    np.testing.assert_allclose(b[..., 0], s[..., 0] + 2 * s[..., 1])
    np.testing.assert_allclose(b[..., 1], s[..., 0] * s[..., 1])
    np.testing.assert_allclose(b[..., 2], run.log_prob)
    np.testing.assert_array_equal(run.posterior_blobs(), b[run.burn::run.thin])
    assert seen and seen[-1][1] == (*seen[-1][0][:2], 3)
