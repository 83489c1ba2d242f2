"""Rank-normalised split R-hat and bulk and tail ESS of many parameters in one pass.

The numbers of ``arviz_stats.base.array_stats.rhat`` (``method="rank"``) and ``.ess`` (``method="bulk"`` and
``"tail"``), from Vehtari, Gelman, Simpson, Carpenter & Bürkner (2021, Bayesian Analysis 16, 667), computed for
all parameters of a (P, chain, draw) array at once: arviz-stats runs its per-parameter functions in a Python
loop over the parameters (about 12 ms for the six of a white-noise fit, a tenth of the fit), these are the same
formulas over arrays:

* **split**: each chain's first and last ``draw // 2`` draws as two chains;
* **rank normalisation**: the average ranks r of all draws of a parameter, z = Phi^-1((r - 3/8) / (S + 1/4));
* **ESS**: Geyer's initial positive, then initial monotone sequence of the autocorrelations (from the FFT
  autocovariance of each chain and the between-chain variance), ESS = S / tau with tau >= 1 / log10(S);
* **bulk ESS** of the z-scores of the split chains; **tail ESS** the smaller of the ESS of the indicators
  ``x <= quantile(p)`` at p and 1 - p; **R-hat** the larger of the split R-hats of the z-scores and of the
  z-scores of the distances from the median (folded).

As arviz-stats, a parameter with a NaN gets NaN; fewer than 4 draws NaN; R-hat needs 2 chains; a parameter
(or indicator) constant to the float resolution has ESS S; R-hat is the bulk one where the folded one is NaN
(chains stuck apart: arviz's ``max``).  Draws are taken as float64 (a float32 array gives the numbers of its
float64 copy).  ``tests/test_rank_stats.py`` checks every number
against arviz-stats.
"""

from __future__ import annotations

import numpy as np
from scipy import fft, special, stats

__all__ = ["ess_bulk", "ess_tail", "rank_diagnostics", "rhat"]

#: Blom's fractional offset of the rank normalisation.
_C = 3.0 / 8.0


def _split(a: np.ndarray) -> np.ndarray:
    """(P, C, D) -> (P, 2C, D // 2): the first and the last half of each chain."""
    half = a.shape[2] // 2
    return np.concatenate([a[:, :, :half], a[:, :, a.shape[2] - half:]], axis=1)


def _z_scale(a: np.ndarray) -> np.ndarray:
    """Rank-normalised z-scores of each parameter's draws (P, M, N), ranks over all its chains."""
    flat = a.reshape(a.shape[0], -1)
    rank = stats.rankdata(flat, method="average", axis=1)
    return special.ndtri((rank - _C) / (flat.shape[1] - 2.0 * _C + 1.0)).reshape(a.shape)


def _ess(a: np.ndarray) -> np.ndarray:
    """ESS (P,) of chains ``a`` (P, M, N) by Geyer's initial monotone sequence."""
    a = np.asarray(a, dtype=float)
    P, M, N = a.shape
    size = M * N
    x = a - a.mean(axis=2, keepdims=True)
    n_fft = fft.next_fast_len(2 * N)
    f = np.fft.rfft(x, n=n_fft, axis=2)
    f *= np.conjugate(f)
    acov = np.fft.irfft(f, n=n_fft, axis=2)[:, :, :N] / N
    chain_mean = a.mean(axis=2)
    mean_var = acov[:, :, 0].mean(axis=1) * N / (N - 1.0)
    var_plus = mean_var * (N - 1.0) / N
    if M > 1:
        var_plus = var_plus + np.var(chain_mean, axis=1, ddof=1)
    macov = acov.mean(axis=1)                                        # (P, N): the chains' mean autocovariance
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = 1.0 - (mean_var[:, None] - macov) / var_plus[:, None]   # every lag's rho-hat
    out = np.zeros((P, N))
    out[:, 0] = 1.0
    out[:, 1] = rho[:, 1]
    even, odd = np.ones(P), rho[:, 1].copy()
    t_end = np.ones(P, dtype=int)
    active = np.ones(P, dtype=bool)
    t = 1
    # Geyer's initial positive sequence: pairs while their sum stays positive
    while True:
        active &= (even + odd > 0.0) & (t < N - 3)
        if not active.any():
            break
        even = np.where(active, rho[:, t + 1], even)
        odd = np.where(active, rho[:, t + 2], odd)
        keep = active & (even + odd >= 0.0)
        out[keep, t + 1] = even[keep]
        out[keep, t + 2] = odd[keep]
        t_end[active] = t + 2
        t += 2
    max_t = t_end - 2
    rows = np.arange(P)
    up = even > 0.0
    out[rows[up], max_t[up] + 1] = even[up]
    # Geyer's initial monotone sequence
    t = 1
    while True:
        on = t <= max_t - 2
        if not on.any():
            break
        before = out[:, t - 1] + out[:, t]
        fix = on & (out[:, t + 1] + out[:, t + 2] > before)
        out[fix, t + 1] = before[fix] / 2.0
        out[fix, t + 2] = before[fix] / 2.0
        t += 2
    lag = np.arange(N)
    tau = -1.0 + 2.0 * np.sum(np.where(lag[None, :] <= max_t[:, None], out, 0.0), axis=1) \
        + np.where(max_t + 1 < N, out[rows, np.minimum(max_t + 1, N - 1)], 0.0)
    tau = np.maximum(tau, 1.0 / np.log10(size))
    ess = size / tau
    ess[np.isnan(out).any(axis=1)] = np.nan
    ess[np.ptp(a.reshape(P, -1), axis=1) < np.finfo(float).resolution] = size
    return ess


def _rhat(a: np.ndarray) -> np.ndarray:
    """Split R-hat (P,) of chains ``a`` (P, M, N)."""
    n = a.shape[2]
    between = n * np.var(a.mean(axis=2), axis=1, ddof=1)
    within = np.var(a, axis=2, ddof=1).mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt((between / within + n - 1) / n)


def _valid(a: np.ndarray, min_chains: int) -> np.ndarray:
    return ~np.isnan(a).reshape(a.shape[0], -1).any(axis=1) & (a.shape[2] >= 4) & (a.shape[1] >= min_chains)


def _masked(a: np.ndarray, min_chains: int, f) -> np.ndarray:
    """``f`` of the valid parameters of ``a``, NaN for the others."""
    out = np.full(a.shape[0], np.nan)
    if a.size == 0:
        return out
    ok = _valid(a, min_chains)
    if ok.any():
        out[ok] = f(a[ok])
    return out


def ess_bulk(a: np.ndarray) -> np.ndarray:
    """Bulk ESS (P,) of draws ``a`` (P, chain, draw)."""
    return _masked(np.asarray(a, dtype=float), 1, lambda x: _ess(_z_scale(_split(x))))


def ess_tail(a: np.ndarray, prob: float) -> np.ndarray:
    """Tail ESS (P,) of draws ``a`` (P, chain, draw): the smaller ESS of the indicators at the ``prob`` and
    ``1 - prob`` quantiles."""
    def tail(x):
        q = np.quantile(x.reshape(x.shape[0], -1), sorted((prob, 1.0 - prob)), axis=1)     # (2, P)
        return np.minimum(*(_ess(_split((x <= qk[:, None, None]).astype(float))) for qk in q))
    return _masked(np.asarray(a, dtype=float), 1, tail)


def rhat(a: np.ndarray) -> np.ndarray:
    """Rank-normalised split R-hat (P,) of draws ``a`` (P, chain, draw): bulk and folded, the larger."""
    def rank(x):
        s = _split(x)
        med = np.median(s.reshape(s.shape[0], -1), axis=1)
        bulk, tail = _rhat(_z_scale(s)), _rhat(_z_scale(np.abs(s - med[:, None, None])))
        return np.where(tail > bulk, tail, bulk)      # as arviz's max(bulk, tail): a NaN tail keeps the bulk
    return _masked(np.asarray(a, dtype=float), 2, rank)


def rank_diagnostics(a: np.ndarray, prob: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bulk ESS, tail ESS at ``prob`` and R-hat, each (P,), of draws ``a`` (P, chain, draw): the numbers of
    :func:`ess_bulk`, :func:`ess_tail` and :func:`rhat`, the z-scores of the split chains ranked once for the bulk
    ESS and the bulk R-hat."""
    a = np.asarray(a, dtype=float)
    out = np.full((3, a.shape[0]), np.nan)
    if a.size == 0:
        return out[0], out[1], out[2]
    ok = _valid(a, 1)
    if ok.any():
        x = a[ok]
        P = x.shape[0]
        s = _split(x)
        two = a.shape[1] >= 2
        # every parameter's rows independent: the z-scores of the draws and of their distances from the median in
        # one ranking, the bulk and the two tails' ESS in one pass (the same numbers as one call each)
        if two:
            med = np.median(s.reshape(P, -1), axis=1)
            z_all = _z_scale(np.concatenate([s, np.abs(s - med[:, None, None])]))
            z, z_fold = z_all[:P], z_all[P:]
        else:
            z = _z_scale(s)
        q = np.quantile(x.reshape(P, -1), sorted((prob, 1.0 - prob)), axis=1)     # (2, P)
        ess = _ess(np.concatenate([z] + [_split((x <= qk[:, None, None]).astype(float)) for qk in q]))
        out[0, ok] = ess[:P]
        out[1, ok] = np.minimum(ess[P:2 * P], ess[2 * P:])
        if two:
            bulk, tail = _rhat(z), _rhat(z_fold)
            out[2, ok] = np.where(tail > bulk, tail, bulk)
    return out[0], out[1], out[2]
