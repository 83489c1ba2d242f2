"""The one MCMC engine: emcee run to convergence, for single fits and both poolings.

It sees only a vectorized log-probability callable ``log_prob(X (W, P)) -> (W,)``
and knows nothing of the physics.

The rule, written once (:class:`Rule`):

* **moves**: emcee's differential-evolution move only (:func:`moves`; emcee
  3.1.6's DE-snooker move is biased), ``vectorize=True``;
* **seeding**: the emcee state is seeded from ``seed`` through a legacy
  ``RandomState``, so a run is reproducible from its seed;
* **start**: :func:`place_walkers` draws walkers around a centre with a given
  covariance and shrinks it until every walker has finite density;
* **checks**: after ``min_steps`` and then at least every ``check_every`` steps,
  spaced geometrically (>= 5 % of the chain) and not before 90 % of
  ``tau_factor`` x tau, so long runs spend O(log N) checks;
* **converged** when, for every watched parameter, N >= ``tau_factor`` x tau;
  the largest tau grew by less than ``tau_rtol`` (5 %) since the previous check
  (a tau still growing means the chain has not yet explored the posterior; a
  tau that falls or wobbles by a few % is estimator noise, and asking it to be
  stable to 1 % made runs last 200-400 tau instead of 50); and on the
  post-burn-in chain thinned by tau_min / 2, the rank-normalized split R-hat
  <= ``max_rhat`` and bulk ESS >= ``min_ess`` (walkers as chains);
  or stop at ``max_steps``;
* **stuck walkers**: a walker that has not moved during a whole check interval
  while the others have - an interval so long that, at the others' acceptance
  rate a, a healthy walker would stay put with probability (1 - a)^n < 1e-6 - is
  moved onto the current position of a randomly chosen moving walker (a repair of
  the burn-in phase: everything before the last repair is discarded as burn-in,
  and tau is estimated after it).  An autocorrelation time that cannot be estimated
  (a parameter that never moved: NaN) means "not converged", never a crash;
* **burn-in** ``burn_factor`` x max tau, and at least the last repair (half the
  chain when that would leave fewer than 10 steps); **thinning** tau_min / 2.

Every number that decided the run is returned in :class:`Chain` and its
:meth:`Chain.diagnostics`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bayes_ves.errors import BadValueError, ComputationError

__all__ = ["Chain", "Rule", "chain_diagnostics", "moves", "nested_rhat", "place_walkers", "run"]


def moves():
    """emcee moves: differential evolution only.

    emcee 3.1.6's DESnookerMove is not reversible (it scales the step by sqrt of the
    distance to the anchor walker: ``u = delta / sqrt(norm)``); in a test against an exact
    grid posterior a 0.8/0.2 DE/snooker mixture gave a 35 % too narrow posterior of a
    population mean, while DEMove alone and the stretch move were right
    (tests/test_pooling.py::test_two_stage_matches_exact_grid).
    """
    import emcee

    return emcee.moves.DEMove()


@dataclass(frozen=True, kw_only=True)
class Rule:
    """The convergence rule (see the module docstring)."""

    max_steps: int = 20000
    min_steps: int = 0
    check_every: int = 100
    tau_factor: float = 50.0
    tau_rtol: float = 0.05
    max_rhat: float = 1.01
    min_ess: float = 400.0
    burn_factor: float = 2.0

    def __post_init__(self):
        for name in ("max_steps", "check_every"):
            v = getattr(self, name)
            if not (isinstance(v, int | np.integer) and v > 0):
                raise BadValueError(f"{name}={v!r} must be a positive integer")
        for name in ("tau_factor", "tau_rtol", "max_rhat", "min_ess", "burn_factor"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0):
                raise BadValueError(f"{name}={v!r} must be a positive number")


def chain_diagnostics(chain: np.ndarray) -> tuple[float, float]:
    """Worst rank-normalized split R-hat and smallest bulk ESS of a (steps, walkers, ndim) chain."""
    import arviz_stats as azs

    # arviz on raw arrays: say which axis is the chain (walkers) and which the draw (steps)
    rhat = azs.rhat(chain, chain_axis=1, draw_axis=0)
    ess = azs.ess(chain, chain_axis=1, draw_axis=0)
    rhat, ess = np.asarray(rhat, dtype=float), np.asarray(ess, dtype=float)
    worst_rhat = float(np.max(rhat)) if np.all(np.isfinite(rhat)) else math.inf
    least_ess = float(np.min(ess)) if np.all(np.isfinite(ess)) else 0.0
    return worst_rhat, least_ess


def place_walkers(log_prob: Callable, centre: np.ndarray, chol: np.ndarray, nwalkers: int,
                  rng: np.random.Generator, *, shrink: float = 0.7, tries: int = 50) -> np.ndarray:
    """Walkers ``centre + L z`` (``chol`` = L, lower-triangular (P, P), or a vector of sds), redrawn
    with L shrunk by ``shrink`` until all have finite log-probability."""
    centre = np.asarray(centre, dtype=float)
    L = np.array(chol, dtype=float)
    if L.ndim == 1:
        L = np.diag(L)
    p0 = centre + rng.standard_normal((nwalkers, centre.size)) @ L.T
    for _ in range(tries):
        bad = ~np.isfinite(log_prob(p0))
        if not bad.any():
            return p0
        L *= shrink
        p0[bad] = centre + rng.standard_normal((int(bad.sum()), centre.size)) @ L.T
    raise ComputationError(f"could not place {nwalkers} walkers inside the posterior's support around {centre}")


@dataclass
class Chain:
    """An emcee run and the numbers that decided it.

    Attributes
    ----------
    samples : ndarray, shape (steps, walkers, ndim)
        The whole chain (burn-in included).
    log_prob : ndarray, shape (steps, walkers), or None
        None for the draws of the deterministic path's grid and importance samplers, whose density the
        result computes on first use.
    tau : ndarray, shape (ndim,)
        Integrated autocorrelation times [steps] (NaN: could not be estimated).
    converged : bool
    burn, thin : int
    rhat, ess : float
        At the last full check (NaN if none was made).
    history : list of tuple
        (steps, max tau[, R-hat, ESS]) at each check.
    acceptance : ndarray, shape (walkers,)
    repairs : list of (step, n_walkers)
        Stuck-walker repairs.
    failed : str
        Which criterion failed ("" when converged).
    blobs : ndarray, shape (steps, walkers, K), optional
        What ``log_prob`` returned beside the log-probability at each stored position
        (``run(..., blobs=K)``), else None.
    """

    samples: np.ndarray
    log_prob: np.ndarray | None
    tau: np.ndarray
    converged: bool
    burn: int
    thin: int
    rule: Rule
    rhat: float = math.nan
    ess: float = math.nan
    history: list = field(default_factory=list)
    acceptance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    repairs: list = field(default_factory=list)
    failed: str = ""
    blobs: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(self.samples.shape[0])

    def posterior(self, *, thin: bool = True) -> np.ndarray:
        """Post-burn-in chain (draws, walkers, ndim), thinned by ``thin`` unless ``thin=False``."""
        return self.samples[self.burn::self.thin if thin else 1]

    def posterior_blobs(self, *, thin: bool = True) -> np.ndarray | None:
        """The blobs (draws, walkers, K) at the positions of :meth:`posterior`, or None."""
        return None if self.blobs is None else self.blobs[self.burn::self.thin if thin else 1]

    def diagnostics(self, names: list[str]) -> dict:
        """Plain-dict record of the run (JSON-able)."""
        tau = [float(t) if math.isfinite(t) else None for t in self.tau]
        r = self.rule
        return {
            "converged": bool(self.converged), "n_steps": self.n_steps, "burn": int(self.burn),
            "thin": int(self.thin), "tau": dict(zip(names, tau, strict=True)), "tau_history": self.history,
            "acceptance": float(np.mean(self.acceptance)),
            "acceptance_per_walker": [float(a) for a in self.acceptance],
            "tau_factor": r.tau_factor, "tau_rtol": r.tau_rtol, "max_steps": r.max_steps, "max_rhat": r.max_rhat,
            "min_ess": r.min_ess, "rhat_check": None if math.isnan(self.rhat) else self.rhat,
            "ess_check": None if math.isnan(self.ess) else self.ess, "repairs": self.repairs,
            "failed": self.failed,
        }


def _tau(sampler, discard: int = 0) -> np.ndarray:
    """Autocorrelation times after ``discard`` steps; NaN when fewer than 2 steps remain."""
    if sampler.iteration - discard < 2:
        return np.full(sampler.ndim, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(sampler.get_autocorr_time(discard=discard, tol=0), dtype=float)


def run(log_prob: Callable, p0: np.ndarray, *, seed: int, rule: Rule, watch: slice = slice(None),
        progress: bool = False, desc: str = "emcee",
        accept: Callable[[np.ndarray, int, np.ndarray | None], str] | None = None, blobs: int = 0) -> Chain:
    """Run emcee from walkers ``p0`` (W, P) until ``rule`` says converged or ``max_steps``.

    Parameters
    ----------
    log_prob : callable
        Vectorized log-probability (W, P) -> (W,).
    p0 : ndarray, shape (W, P)
        Start (finite log-probability for every walker: :func:`place_walkers`).
    seed : int
    rule : Rule
    watch : slice
        The parameters the convergence rule judges (default all).
    progress : bool
        A tqdm progress bar (if tqdm is installed).
    accept : callable, optional
        A further criterion, called as ``accept(chain, n_steps, blobs)`` with the post-burn-in,
        thinned chain (draws, W, P) and its blobs (draws, W, K; None without) when the rule holds:
        "" to accept, else the reason it failed (sampling then goes on).  The fits use it to judge
        the amplitudes drawn after integrating them out.
    blobs : int
        With K > 0, ``log_prob`` returns ``(log_prob (W,), blob (W, K))``: K numbers per position
        that the chain keeps (:attr:`Chain.blobs`; emcee's blobs) - the fits keep the amplitudes'
        conditional moments, so that drawing them needs no second evaluation.
    """
    r = _Run(log_prob, p0, seed=seed, rule=rule, watch=watch, blobs=blobs)
    bar = _progress_bar(rule.max_steps, desc) if progress else None
    try:
        next_check = max(rule.check_every, rule.min_steps)
        while r.sampler.iteration < rule.max_steps:
            n = min(next_check - r.sampler.iteration, rule.max_steps - r.sampler.iteration)
            r.advance(n)
            if bar is not None:
                bar.update(n)
            finite, tmax = r.measure_tau()
            if bar is not None and finite:
                bar.set_postfix(tau=f"{tmax:.1f}", need=int(rule.tau_factor * tmax))
            if r.judge(finite, tmax, accept):
                break
            next_check = r.next_check(finite, tmax)
    finally:
        if bar is not None:
            bar.close()
    return r.chain()


class _Run:
    """One emcee run under a :class:`Rule`, in named steps: :meth:`advance` (sample, then repair stuck
    walkers), :meth:`measure_tau`, :meth:`judge` (the rule and ``accept``), :meth:`next_check`,
    :meth:`chain`."""

    def __init__(self, log_prob, p0, *, seed, rule, watch, blobs):
        import emcee

        self.emcee, self.rule, self.watch, self.n_blobs = emcee, rule, watch, blobs
        nwalkers, ndim = p0.shape
        fn = log_prob
        if blobs:
            def fn(x):
                lp, blob = log_prob(x)
                return list(zip(lp, blob, strict=True))    # emcee's form: (log_prob, blob) per walker
        self.sampler = emcee.EnsembleSampler(nwalkers, ndim, fn, vectorize=True, moves=moves(),
                                             blobs_dtype=np.float64 if blobs else None)
        self.state = emcee.State(p0, random_state=np.random.RandomState(int(seed) % 2**32).get_state())
        self.repair_rng = np.random.default_rng([int(seed) % 2**32, 7])
        self.tau_prev = None
        self.tau = None
        self.converged = False
        self.history, self.repairs = [], []
        self.rhat = self.ess = math.nan
        self.last_repair = 0

    def advance(self, n: int) -> None:
        """``n`` more steps; then walkers that did not move at all are put on healthy ones."""
        start = self.sampler.iteration
        before = np.array(self.state.coords, copy=True)
        # after a repair two walkers may coincide (DE's small jitter separates them): no start check
        self.state = self.sampler.run_mcmc(self.state, n, progress=False, skip_initial_state_check=bool(self.repairs))
        stuck = self._stuck(self.sampler.get_chain()[start:], before, n)
        if stuck.any():
            self._repair(stuck)

    @staticmethod
    def _stuck(block: np.ndarray, before: np.ndarray, n: int) -> np.ndarray:
        """Walkers not moved at all over this interval while others did, over an interval a healthy
        walker would not sit out (probability (1 - a)^n < 1e-6 at the others' acceptance a)."""
        moved = np.any(block != before[None], axis=(0, 2))
        stuck = ~moved
        if stuck.any() and not stuck.all():
            steps_moved = np.count_nonzero(np.any(np.diff(block[:, moved], axis=0) != 0, axis=2))
            a = steps_moved / max(1, (n - 1) * int(moved.sum()))
            if not (a > 0 and n * -math.log1p(-min(a, 0.999999)) > 14.0):
                stuck[:] = False
        if stuck.all():
            stuck[:] = False
        return stuck

    def _repair(self, stuck: np.ndarray) -> None:
        """Stuck walkers take the positions (and log-probabilities, blobs) of randomly chosen healthy ones."""
        good = np.flatnonzero(~stuck)
        pick = self.repair_rng.choice(good, size=int(stuck.sum()))
        state = self.state
        coords = np.array(state.coords, copy=True)
        coords[stuck] = coords[pick]
        lp = np.array(state.log_prob, copy=True)
        lp[stuck] = lp[pick]
        kept = None
        if state.blobs is not None:
            kept = np.array(state.blobs, copy=True)
            kept[stuck] = kept[pick]
        self.state = self.emcee.State(coords, log_prob=lp, blobs=kept, random_state=state.random_state)
        self.repairs.append((int(self.sampler.iteration), int(stuck.sum())))
        self.last_repair = self.sampler.iteration
        self.tau_prev = None

    def measure_tau(self) -> tuple[bool, float]:
        """The autocorrelation times since the last repair; whether they are finite and the largest."""
        self.tau = _tau(self.sampler, self.last_repair)
        tw = self.tau[self.watch]
        finite = bool(np.all(np.isfinite(tw)) and np.all(tw > 0))
        tmax = float(np.max(tw)) if finite else math.inf
        self.history.append((int(self.sampler.iteration), tmax if finite else None))
        return finite, tmax

    def judge(self, finite: bool, tmax: float, accept) -> bool:
        """The rule: tau stable and N >= tau_factor x tau, then R-hat and ESS, then ``accept``."""
        rule, sampler, watch = self.rule, self.sampler, self.watch
        try:
            if not (finite and self.tau_prev is not None):
                return False
            stable = tmax < (1.0 + rule.tau_rtol) * float(np.max(self.tau_prev[watch]))
            long_enough = sampler.iteration - self.last_repair >= rule.tau_factor * tmax
            if not (stable and long_enough):
                return False
            burn, thin = _burn_thin(self.tau[watch], sampler.iteration, self.last_repair, rule)
            self.rhat, self.ess = chain_diagnostics(sampler.get_chain(discard=burn, thin=thin)[:, :, watch])
            self.history[-1] += (self.rhat, self.ess)
            if not (self.rhat <= rule.max_rhat and self.ess >= rule.min_ess):
                return False
            extra = "" if accept is None else accept(
                sampler.get_chain(discard=burn, thin=thin), int(sampler.iteration),
                sampler.get_blobs(discard=burn, thin=thin) if self.n_blobs else None)
            if extra:
                self.history[-1] += (extra,)
                return False
            self.converged = True
            return True
        finally:
            self.tau_prev = self.tau if finite else None

    def next_check(self, finite: bool, tmax: float) -> int:
        """The step of the next check: soon enough to stop near N = tau_factor x tau, not too often."""
        it = self.sampler.iteration
        need = int(0.9 * self.rule.tau_factor * tmax) - (it - self.last_repair) if finite else 0
        return it + max(self.rule.check_every, it // 20, need)

    def chain(self) -> Chain:
        """The run as a :class:`Chain`: burn-in and thinning from the final tau, and why it did not converge."""
        rule, sampler, watch = self.rule, self.sampler, self.watch
        tau = _tau(sampler, self.last_repair)
        finite = np.all(np.isfinite(tau[watch])) and np.all(tau[watch] > 0)
        n_steps = sampler.iteration
        if finite:
            burn, thin = _burn_thin(tau[watch], n_steps, self.last_repair, rule)
        else:
            burn, thin = max(n_steps // 2, self.last_repair), 1
        failed = "" if self.converged else _failed(tau[watch], n_steps - self.last_repair, rule, self.history,
                                                   self.rhat, self.ess, bool(self.repairs))
        return Chain(samples=sampler.get_chain(), log_prob=sampler.get_log_prob(), tau=tau,
                     converged=self.converged, burn=int(min(burn, max(n_steps - 1, 0))), thin=int(thin), rule=rule,
                     rhat=self.rhat, ess=self.ess, history=self.history,
                     acceptance=np.asarray(sampler.acceptance_fraction, dtype=float), repairs=self.repairs,
                     failed=failed, blobs=sampler.get_blobs() if self.n_blobs else None)


def _burn_thin(tau: np.ndarray, n_steps: int, last_repair: int, rule: Rule) -> tuple[int, int]:
    burn = max(math.ceil(rule.burn_factor * float(np.max(tau))), last_repair)
    if burn >= n_steps - 10:
        burn = max(n_steps // 2, last_repair)
    thin = max(1, int(0.5 * float(np.min(tau))))
    return burn, thin


def _failed(tau, n_eff, rule, history, rhat, ess, repaired=False) -> str:
    """Which criteria of the rule the last state fails, in words."""
    if not (np.all(np.isfinite(tau)) and np.all(tau > 0)):
        if n_eff < 100:
            return f"the chain is too short ({n_eff} steps) to estimate the autocorrelation time"
        return "the autocorrelation time could not be estimated (a parameter did not move)"
    out = []
    tmax = float(np.max(tau))
    if n_eff < rule.tau_factor * tmax:
        since = " since the last stuck-walker repair" if repaired else ""
        out.append(f"N = {n_eff} steps{since} < {rule.tau_factor:.0f} x tau = {rule.tau_factor * tmax:.0f}")
    taus = [h[1] for h in history[-2:] if h[1] is not None]
    if len(taus) == 2 and taus[1] >= (1.0 + rule.tau_rtol) * taus[0]:
        out.append(f"tau still growing by more than {rule.tau_rtol:.0%} ({taus[0]:.1f} -> {taus[1]:.1f} steps)")
    if not math.isnan(rhat) and rhat > rule.max_rhat:
        out.append(f"R-hat {rhat:.3f} > {rule.max_rhat}")
    if not math.isnan(ess) and ess < rule.min_ess:
        out.append(f"ESS {ess:.0f} < {rule.min_ess:.0f}")
    return "; ".join(out) or "the criteria were not all met at one check"


def _progress_bar(total: int, desc: str):
    try:
        from tqdm.auto import tqdm
    except ImportError:                      # progress is a convenience: never a reason to fail
        return None
    return tqdm(total=total, desc=desc, unit="step")


def nested_rhat(chain: np.ndarray, n_super: int = 4) -> float:
    """Worst nested R-hat of a (steps, walkers, ndim) chain, the walkers split into ``n_super``
    superchains of consecutive walkers (Margossian et al. 2024, Bayesian Analysis, "Nested R-hat:
    assessing the convergence of Markov chain Monte Carlo when running many short chains").

    ``sqrt(1 + B / W)`` per parameter, with B the variance between the superchains' means and W
    the mean over superchains of the variance between their walkers' means plus the walkers'
    mean within-walker variance.  It compares groups of walkers, not single walkers: an
    ensemble of many short walkers that has converged passes it at a length where the per-walker
    R-hat (:func:`chain_diagnostics`) still exceeds 1.01 from the walkers' own Monte Carlo noise.

    Parameters
    ----------
    chain : ndarray, shape (steps, walkers, ndim)
        Post-burn-in (thinned) chain; walkers beyond a multiple of ``n_super`` are left out.
    n_super : int
        Number of superchains (at least 2).

    Returns
    -------
    float
        The largest nested R-hat over the parameters (inf when it cannot be computed).
    """
    chain = np.asarray(chain, dtype=float)
    steps, walkers, ndim = chain.shape
    per = walkers // int(n_super)
    if n_super < 2 or per < 1 or steps < 2:
        raise BadValueError(f"nested R-hat needs >= 2 superchains of >= 1 walker and >= 2 steps; got "
                            f"{walkers} walkers, {steps} steps, n_super={n_super}")
    c = chain[:, :n_super * per].reshape(steps, n_super, per, ndim)
    walker_mean = c.mean(axis=0)                                        # (K, M, P)
    between = walker_mean.mean(axis=1).var(axis=0, ddof=1)              # (P,)
    among = walker_mean.var(axis=1, ddof=1) if per > 1 else np.zeros((n_super, ndim))
    within = (among + c.var(axis=0, ddof=1).mean(axis=1)).mean(axis=0)  # (P,)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(1.0 + between / within)
    return float(np.max(r)) if np.all(np.isfinite(r)) else math.inf
