"""The contact grid: the deterministic posterior of the contact offset ``d0`` and one parameter in which the
noise model's moments are a quadratic (AR(1)'s rho, :attr:`~bayes_ves.noise.base.NoiseModel.quadratic`), the
amplitudes, the baseline and the noise scale integrated out
(:class:`~bayes_ves.inference.quadrature.ScaleMarginal`).

Why a grid of its own.  Under AR(1) noise the innovations difference neighbouring points, and every point that
crosses the contact as ``d0`` moves steps their sum: ``log p(d0 | rho, y)`` is smooth between consecutive sample
depths and kinked at each, a random walk of about 0.3 nats over the posterior's sd on bench_fit's curves.  The grid
in a basin's whitened coordinates (:mod:`bayes_ves.inference.quadrature`) put its cells across the kinks, and its
halvings did not converge (0.05-0.10 sd at step 1/2 and 0.04 at 1/4 on every AR(1) curve).  Here:

* **d0 on the samples.**  The nodes of ``d0`` are the sample depths in its range (where the kinks are) and the
  range's ends, no interval wider than 1/:data:`CELLS_PER_SD` of d0's sd (beyond the first sample, where every
  point is in contact, and between sparse samples the density is smooth but not straight in its log).  Across a
  cell the log of d0's marginal is interpolated linearly (exact for an exponential piece); between kinks the
  density is smooth, so the rule converges as the square of the cell.  The range grows until its ends lie
  :data:`EDGE_NATS` below the marginal's peak.
* **rho from three passes.**  At a fixed geometry the moments are a quadratic in rho: three passes over the curve
  per ``d0`` node give them at any rho, and rho is integrated at each node over a lattice of its conditional
  (its frame, mode and sd, from Newton's steps on three-point parabolas at every other node, the mean of its
  neighbours' between; cells of ``h`` sd over +-:data:`RHO_WIDTH` sd, cut to the prior box; each cell's mass the
  density's ratio to the frame's normal at its centre times the normal's mass of the cell, exact for a normal).
* **Levels.**  The first takes every other node (its d0 cells span two sample spacings, a kink inside each) and
  rho in cells of 1 sd; the second every node and 0.5 sd; a third halves both where the mass is (all but
  :data:`PRUNE_MASS`), :data:`RHO_STEPS`.  The grid has converged when the 5/50/95 % quantiles of every parameter -
  the linear variables and the scale included, computed from the cells (:meth:`_Level.quantiles`), not drawn -
  move by less than the tolerance in sd between the last two levels; that change is recorded as the error
  estimate.
* **Draws** from the last level's cells: ``d0`` by inverse CDF of its interpolated marginal, rho from the lattice
  of the cell's left or right node (as likely as the point is near it), then the scale and the linear variables
  from their exact conditionals (:meth:`~bayes_ves.inference.quadrature.ScaleMarginal.draw`) with the conditional
  mean and residual sum interpolated between the two nodes at that rho.  Their weights are the linear variables'
  priors (Pareto-smoothed and checked as every deterministic path's).

It declines - and the caller runs the profile sampler - where the range spans more than :data:`MAX_NODES` sample
spacings, where a third level would take more than :data:`MAX_CELLS` cells, or where rho's conditional reaches
beyond its lattice.  Bench_fit's AR(1) curves (2000 points): 150-170 nodes at the first level, 300-330 at the second,
900-1300 passes over the curve in all against the profile sampler's 6000.
"""

from __future__ import annotations

import math

import numpy as np

from bayes_ves.inference.cells import (
    QUANTILES,
    cell_quantiles,
    log_cell_mass,
    mixture_quantiles,
    truncated_draw,
    truncated_moments,
)
from bayes_ves.inference.logsum import log_sum_exp

__all__ = ["EDGE_NATS", "MAX_NODES", "PRUNE_MASS", "RHO_STEPS", "RHO_WIDTH", "contact_grid"]

#: The range of d0 grows until the log of its marginal at both ends lies this far below its peak (a normal's
#: 6 sd: 2e-9 of its mass beyond)...
EDGE_NATS = 18.0
#: ... to this many of the marginal's sds as far as the range seen so far shows it.
RANGE_SD = 7.0
#: More intervals than this between the range's nodes (sample depths, split where too few or too far apart): the
#: path declines (the profile sampler runs); a contact offset that wide is many sample spacings per sd.
MAX_NODES = 1200
#: The most cells a level may take (the third level of a wide contact offset's grid, 43000 cells, took 1.3 s; the
#: profile sampler 0.4 s).
MAX_CELLS = 25000
#: No interval between nodes (at the finer of the first two levels) wider than the contact offset's sd over this.
CELLS_PER_SD = 8.0
#: Fewer sample depths in the range than this: each interval is split until the first level has as many.
MIN_NODES = 40
#: The half-width of rho's lattice about its conditional mode, in conditional sds (a normal leaves 6e-7 of its mass
#: beyond 5 sd: a 5 % quantile moves by 6e-6 sd).
RHO_WIDTH = 5.0
#: rho's cells at the levels, in conditional sds (d0's cells halve with them: two sample spacings, one, a half).
RHO_STEPS = (1.0, 0.5, 0.25)
#: A level halves only the cells of the level before that hold all but this share of its mass.
PRUNE_MASS = 1e-7
#: The largest mass share the outermost cells of rho's lattice may hold at a node, as a multiple of a normal's share
#: there (else the conditional's tail reaches beyond the lattice: the path declines).
LATTICE_EDGE = 10.0
#: Newton's steps for the frame of rho's lattice at a first-level node (from its neighbour's).
NEWTON_STEPS = 3
#: The scale's quantiles take each cell of rho as this many sub-cells: the scale's conditional given (d0, rho) is
#: narrow (1/sqrt(2m) of it) against its spread along rho, and one normal a cell made the mixture ripple (0.014 sd
#: between rho's steps 1 and 1/2 on bench_fit's curves; 2 sub-cells and log Q quadratic across them: 0.0012).
SCALE_SPLIT = 2
#: The quantiles leave out the lightest cells holding together this share of the mass (a 5 % quantile moves by
#: less than 1e-5 sd).
QUANTILE_DROP = 1e-6
#: Weighted draws per equal-weight draw returned (the weights are the linear variables' priors, near even).
DRAW_FACTOR = 2


class _Decline(Exception):
    """The contact grid does not apply; the message says why."""


class _Nodes:
    """The d0 nodes: their moments' quadratic in the other parameter and its conditional at each."""

    def __init__(self, sm, i_d: int, i_q: int, z_ref: np.ndarray, q0: float, dq: float, rec: dict) -> None:
        self.sm, self.i_d, self.i_q, self.z_ref, self.q0, self.dq, self.rec = sm, i_d, i_q, z_ref, q0, dq, rec
        self.q_lo, self.q_hi = float(sm.lo[i_q]), float(sm.hi[i_q])
        self.d = np.zeros(0)
        self.C = np.zeros((0, 3, 5, 5))
        self.inside = np.zeros(0, dtype=bool)
        self.m = np.zeros(0)
        self.s = np.zeros(0)

    def rows(self, d0: np.ndarray, q: np.ndarray) -> np.ndarray:
        Z = np.tile(self.z_ref, (d0.size, 1))
        Z[:, self.i_d], Z[:, self.i_q] = d0, q
        return Z

    def _quadratic(self, d0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3, 5, 5) coefficients of M(q) = C0 + t C1 + t² C2, t = (q - q0) / dq, and the in-domain flag."""
        sm = self.sm
        # the three values at each contact offset in consecutive rows: the kernel builds its basis once for them
        q = np.tile(self.q0 + self.dq * np.array([-1.0, 0.0, 1.0]), d0.size)
        v = sm.unit_rows(self.rows(np.repeat(d0, 3), q))
        out = sm.mpost.force_model.moments(sm.mpost.depth, sm.mpost.force, v, reduction=sm.nm.moments_reduction(v))
        if out is None:
            raise _Decline("the force model has no moments kernel here (numba is not installed)")
        self.rec["evaluations"] += 3 * d0.size
        M = out[0].reshape(d0.size, 3, 5, 5)
        Mm, M0, Mp = M[:, 0], M[:, 1], M[:, 2]
        return np.stack([M0, 0.5 * (Mp - Mm), 0.5 * (Mp - 2.0 * M0 + Mm)], axis=1), out[1][1::3]

    def moments(self, C: np.ndarray, inside: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The moments (W, 5, 5) at ``q`` (W,) from rows' coefficients ``C`` (W, 3, 5, 5)."""
        t = ((q - self.q0) / self.dq)[:, None, None]
        return C[:, 0] + t * C[:, 1] + t * t * C[:, 2], inside

    def evaluate(self, C, inside, d0, q):
        """The scale-marginal log density and its ``aux`` at (d0, q) (W,) from coefficients ``C``."""
        self.rec["lattice_rows"] = self.rec.get("lattice_rows", 0) + int(d0.size)
        return self.sm.evaluate(self.rows(d0, q), moments=self.moments(C, inside, q))

    def _conditional(self, C, inside, d0, m, h) -> tuple[np.ndarray, np.ndarray]:
        """The other parameter's conditional mode and sd at nodes ``d0``: Newton's steps on three-point
        parabolas, from ``m`` with spacing ``h`` (arrays (n,))."""
        n = d0.size
        Cr, ir, dr = np.repeat(C, 3, axis=0), np.repeat(inside, 3), np.repeat(d0, 3)
        for _ in range(NEWTON_STEPS):
            q = (m[:, None] + h[:, None] * np.array([-1.0, 0.0, 1.0])).reshape(-1)
            lp, _ = self.evaluate(Cr, ir, dr, q)
            lp = lp.reshape(n, 3)
            with np.errstate(divide="ignore", invalid="ignore"):          # rows outside the domain: -inf
                c2 = (lp[:, 2] - 2.0 * lp[:, 1] + lp[:, 0]) / (h * h)
                g = (lp[:, 2] - lp[:, 0]) / (2.0 * h)
                ok = np.all(np.isfinite(lp), axis=1) & (c2 < 0)
                step = np.where(ok, -g / c2, 0.0)
            step = np.clip(step, -3.0 * h, 3.0 * h)
            span = self.q_hi - self.q_lo
            m = np.clip(m + step, self.q_lo + 1e-9 * span, self.q_hi - 1e-9 * span)
            h = np.where(ok, 1.0 / np.sqrt(np.where(ok, -c2, 1.0)), h)
            if np.all(np.abs(step) < 1e-3 * h):
                break
        return m, h

    def add(self, d_new: np.ndarray, m0: float, h0: float, *, newton: bool = True) -> None:
        """Nodes at ``d_new`` (sorted, none already here), kept sorted.  Their lattices' frames (the other
        parameter's conditional mode and sd) by Newton's steps from the mean of their neighbours' (or ``m0``,
        ``h0``: the first nodes), or without ``newton`` that mean itself (a frame need not be the conditional's
        exactly: each cell's mass is the density's ratio to it; the halvings judge the rule)."""
        if d_new.size == 0:
            return
        C, inside = self._quadratic(d_new)
        if self.d.size:
            j = np.clip(np.searchsorted(self.d, d_new), 1, self.d.size - 1)
            m, h = 0.5 * (self.m[j - 1] + self.m[j]), 0.5 * (self.s[j - 1] + self.s[j])
        else:
            m, h = np.full(d_new.size, m0), np.full(d_new.size, h0)
        if newton or not self.d.size:
            m, h = self._conditional(C, inside, d_new, m, h)
        order = np.argsort(np.concatenate([self.d, d_new]), kind="stable")
        self.d = np.concatenate([self.d, d_new])[order]
        self.C = np.concatenate([self.C, C])[order]
        self.inside = np.concatenate([self.inside, inside])[order]
        self.m = np.concatenate([self.m, m])[order]
        self.s = np.concatenate([self.s, h])[order]


class _Level:
    """One level of the grid: the d0 nodes' lattices in the other parameter and the d0 cells between nodes."""

    def __init__(self, nodes: _Nodes, h: float, u_range: tuple[float, float], sel: np.ndarray | None = None) -> None:
        self.nodes, self.h = nodes, h
        # the nodes as they are now (a finer level adds to them), or those of ``sel``
        idx = np.arange(nodes.d.size) if sel is None else sel
        self.d, self.C, self.inside, self.m, self.s = (nodes.d[idx], nodes.C[idx], nodes.inside[idx], nodes.m[idx],
                                                       nodes.s[idx])
        lo_u, hi_u = u_range
        edges = np.arange(-RHO_WIDTH, RHO_WIDTH + 1e-9, h)
        a0, b0 = edges[:-1], edges[1:]
        keep = (b0 > lo_u) & (a0 < hi_u)
        a0, b0 = a0[keep], b0[keep]
        n, J = self.d.size, a0.size
        m, s = self.m[:, None], self.s[:, None]
        # cut to the prior box of the other parameter
        ulo, uhi = (nodes.q_lo - m) / s, (nodes.q_hi - m) / s
        a, b = np.maximum(a0[None, :], ulo), np.minimum(b0[None, :], uhi)
        valid = b > a
        uc = np.where(valid, 0.5 * (a + b), 0.0)
        self.a, self.b, self.uc, self.valid = a, b, uc, valid
        self.J = J
        logmass = np.full((n, J), -np.inf)
        M = nodes.sm.k
        self.mean = np.zeros((n, J, M))
        self.root2 = np.zeros((n, J, M))
        self.Q = np.ones((n, J))
        idx_n, idx_j = np.nonzero(valid)
        if idx_n.size:
            q = self.m[idx_n] + self.s[idx_n] * uc[idx_n, idx_j]
            lp, aux = nodes.evaluate(self.C[idx_n], self.inside[idx_n], self.d[idx_n], q)
            u = uc[idx_n, idx_j]
            base = log_cell_mass(a[idx_n, idx_j], b[idx_n, idx_j])
            logmass[idx_n, idx_j] = lp + 0.5 * u * u + 0.5 * math.log(2 * math.pi) + np.log(self.s[idx_n]) + base
            self.mean[idx_n, idx_j] = aux["mean"]
            self.root2[idx_n, idx_j] = np.sum(aux["root"] ** 2, axis=2)
            self.Q[idx_n, idx_j] = aux["Q"]
        self.logmass = np.where(np.isfinite(logmass), logmass, -np.inf)
        with np.errstate(divide="ignore"):
            self.lm = log_sum_exp(self.logmass, axis=1)                        # log of d0's marginal at the nodes
        # each cell's log share of its node's mass (-inf at a node without any)
        self.share = np.full_like(self.logmass, -np.inf)
        np.subtract(self.logmass, self.lm[:, None], out=self.share, where=np.isfinite(self.lm)[:, None])
        # the d0 cells: log-linear between consecutive nodes
        self.w = np.diff(self.d)
        la, lb = self.lm[:-1], self.lm[1:]
        finite = np.isfinite(la) & np.isfinite(lb)           # a node outside the domain: its cells hold nothing
        self.slope = np.clip(np.subtract(lb, la, out=np.zeros(la.size), where=finite), -500.0, 500.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean_exp = np.where(np.abs(self.slope) > 1e-8, np.log(np.expm1(self.slope) / self.slope), 0.5 * self.slope)
            self.cell_logmass = np.where(finite, la + mean_exp + np.log(self.w), -np.inf)
        if not np.any(np.isfinite(self.cell_logmass)):
            raise _Decline("the grid found no posterior mass")
        self.cell_mass = np.exp(self.cell_logmass - log_sum_exp(self.cell_logmass))

    def edge_nats(self) -> float:
        """How far below the peak of d0's marginal its ends lie (nats; the smaller end)."""
        top = float(np.max(self.lm))
        return top - max(float(self.lm[0]), float(self.lm[-1]))

    def lattice_edge(self) -> float:
        """The largest share of a node's mass in the outermost cells of its lattice, as a multiple of the share a
        normal would have there (over nodes with mass; the cells a prior bound cuts off are not an edge)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            excess = self.share - log_cell_mass(self.a, self.b)
        J = self.valid.shape[1]
        first = np.argmax(self.valid, axis=1)
        last = J - 1 - np.argmax(self.valid[:, ::-1], axis=1)
        rows = np.arange(self.valid.shape[0])
        edge = np.full(rows.size, -np.inf)
        for col, bound in ((first, np.abs(self.a[rows, first] + RHO_WIDTH) < 1e-9),
                           (last, np.abs(self.b[rows, last] - RHO_WIDTH) < 1e-9)):
            # only a cell at the lattice's own end (not one a prior bound cut) is an edge
            edge = np.where(bound & self.valid[rows, col], np.maximum(edge, excess[rows, col]), edge)
        weight = self.node_weights()
        heavy = np.where(weight > 1e-9, edge, -np.inf)
        return float(np.exp(np.max(heavy))) if np.isfinite(np.max(heavy)) else 0.0

    def node_weights(self) -> np.ndarray:
        """Each node's share of the mass (half of each adjoining d0 cell's)."""
        w = np.zeros(self.d.size)
        w[:-1] += 0.5 * self.cell_mass
        w[1:] += 0.5 * self.cell_mass
        return w

    def u_range(self) -> tuple[float, float]:
        """The lattice's cells (in conditional sds) that carry mass, for the next level's lattice."""
        weight = self.node_weights()
        use = (self.share > math.log(1e-12)) & (weight[:, None] > 1e-12)
        if not use.any():
            return -RHO_WIDTH, RHO_WIDTH
        return float(np.min(self.a[use])), float(np.max(self.b[use]))

    # -- quantiles -------------------------------------------------------------------------------
    def place(self, c: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Where (0-1 across the cell) d0's marginal holds the fractions ``f`` of cells ``c`` (arrays): the inverse
        of the cell's CDF, its log density straight across it."""
        d = self.slope[c]
        small = np.abs(d) <= 1e-8
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            s = np.where(small, f, np.log1p(f * np.expm1(d)) / np.where(small, 1.0, d))
        return np.clip(s, 0.0, 1.0)

    def d0_quantiles(self, q=QUANTILES) -> np.ndarray:
        cum = np.cumsum(self.cell_mass)
        target = np.asarray(q, dtype=float)
        c = np.minimum(np.searchsorted(cum, target), cum.size - 1)
        before = np.where(c > 0, cum[c - 1], 0.0)
        s = self.place(c, np.clip((target - before) / np.maximum(self.cell_mass[c], 1e-300), 0.0, 1.0))
        return self.d[c] + s * self.w[c]

    def d0_spread(self) -> tuple[float, float]:
        """The mean and the sd of d0's marginal (its cells at their centres)."""
        dc = self.d[:-1] + 0.5 * self.w
        mean = float(self.cell_mass @ dc)
        return mean, math.sqrt(max(float(self.cell_mass @ (dc - mean) ** 2), 0.0))

    def quantiles(self, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The quantiles (P + M + 1, 3) in the order of the names (d0 and the other parameter as the scale-marginal
        names them), the linear variables and the scale, and their sds; ``start``: the coarser level's, where
        Newton's steps start."""
        nodes, sm = self.nodes, self.nodes.sm
        w = np.where(self.valid, self.node_weights()[:, None] * np.exp(self.share), 0.0)
        ii, jj = np.nonzero(w > 0)
        wk = w[ii, jj]
        order = np.argsort(wk)
        light = np.cumsum(wk[order]) <= QUANTILE_DROP * wk.sum()      # the lightest cells, QUANTILE_DROP of the mass
        use = np.ones(wk.size, dtype=bool)
        use[order[light]] = False
        ii, jj = ii[use], jj[use]
        wk = wk[use] / wk[use].sum()
        a, b, uc = self.a[ii, jj], self.b[ii, jj], self.uc[ii, jj]
        m_off, var = truncated_moments(a, b)
        m_off = m_off - uc                                   # the cell's mean from its evaluation point
        q_mode, q_scale = self.m[ii], self.s[ii]
        P = len(sm.names)
        qs_q = cell_quantiles(wk, a, b, q_mode, q_scale, start=None if start is None else start[nodes.i_q])
        # the linear variables and the scale: each cell a normal with its conditional moments, shifted and
        # spread by their slope across the cell in the other parameter (central differences along the lattice)
        mean, Q = self.mean, self.Q
        dmean, dQ = np.zeros_like(mean), np.zeros_like(Q)
        both = self.valid[:, 2:] & self.valid[:, :-2]
        du = np.where(both, self.uc[:, 2:] - self.uc[:, :-2], 1.0)
        dmean[:, 1:-1] = np.where(both[..., None], (mean[:, 2:] - mean[:, :-2]) / du[..., None], 0.0)
        dQ[:, 1:-1] = np.where(both, (Q[:, 2:] - Q[:, :-2]) / du, 0.0)
        dm, dq = dmean[ii, jj], dQ[ii, jj]
        quad = np.maximum(Q[ii, jj] + dq * m_off, 1e-300)
        s_hat = np.sqrt(quad / sm.m)
        mu_lin = mean[ii, jj] + dm * m_off[:, None]
        sd_lin = np.sqrt(s_hat[:, None] ** 2 * self.root2[ii, jj] + dm**2 * var[:, None])
        qs_lin = mixture_quantiles(wk, mu_lin, sd_lin, start=None if start is None else start[P:-1])
        # the scale: its conditional is narrow against its spread along rho, and curved there (AR(1): as
        # 1/sqrt(1 - rho²)), so each cell in SCALE_SPLIT sub-cells, log Q quadratic across each cell
        edges = a[:, None] + (b - a)[:, None] * (np.arange(SCALE_SPLIT + 1) / SCALE_SPLIT)[None, :]
        sa, sb = edges[:, :-1], edges[:, 1:]
        share = np.exp(log_cell_mass(sa, sb) - log_cell_mass(a, b)[:, None])
        sub_off, sub_var = truncated_moments(sa, sb)
        sub_off = sub_off - uc[:, None]
        g1, g2 = self._log_q_slopes()
        d1, d2 = g1[ii, jj][:, None], g2[ii, jj][:, None]
        log_q = np.log(np.maximum(Q[ii, jj], 1e-300))[:, None] + d1 * sub_off + 0.5 * d2 * (sub_var + sub_off**2)
        s_sub = np.exp(0.5 * (log_q - math.log(sm.m)))
        # the spread of s within a sub-cell: ds = s/2 dlogQ
        sd_sub = np.sqrt(s_sub**2 / (2 * sm.m) + (0.5 * s_sub) ** 2 * (d1 + d2 * sub_off) ** 2 * sub_var)
        w_sub = (wk[:, None] * share).reshape(-1)
        qs_s = mixture_quantiles(w_sub / w_sub.sum(), s_sub.reshape(-1, 1), sd_sub.reshape(-1, 1),
                                 start=None if start is None else start[-1:])
        out = np.empty((P + mu_lin.shape[1] + 1, len(QUANTILES)))
        out[nodes.i_d] = self.d0_quantiles()
        out[nodes.i_q] = qs_q
        out[P:-1] = qs_lin
        out[-1] = qs_s[0]
        # the sds: d0's from its cells (centres), the others' from the cells' mixtures
        sd_d = max(self.d0_spread()[1], 1e-150)
        x_q = q_mode + q_scale * (uc + m_off)
        mq = float(wk @ x_q)
        sd_q = math.sqrt(max(float(wk @ (q_scale**2 * var + x_q**2)) - mq * mq, 1e-300))
        m1 = wk @ mu_lin
        sd_rest = np.sqrt(np.maximum(wk @ (sd_lin**2 + mu_lin**2) - m1**2, 1e-300))
        ws = w_sub / w_sub.sum()
        ms = float(ws @ s_sub.reshape(-1))
        sd_s = math.sqrt(max(float(ws @ (sd_sub.reshape(-1) ** 2 + s_sub.reshape(-1) ** 2)) - ms * ms, 1e-300))
        sds = np.empty(out.shape[0])
        sds[nodes.i_d], sds[nodes.i_q], sds[P:-1], sds[-1] = sd_d, sd_q, sd_rest, sd_s
        return out, sds

    def _log_q_slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivatives of log Q along each node's lattice (per u), from its neighbours (zero where
        a neighbour is missing)."""
        logq = np.log(np.maximum(self.Q, 1e-300))
        g1, g2 = np.zeros_like(logq), np.zeros_like(logq)
        both = self.valid[:, 2:] & self.valid[:, :-2] & self.valid[:, 1:-1]
        u0, u1, u2 = self.uc[:, :-2], self.uc[:, 1:-1], self.uc[:, 2:]
        l0, l1, l2 = logq[:, :-2], logq[:, 1:-1], logq[:, 2:]
        with np.errstate(divide="ignore", invalid="ignore"):
            s01, s12 = (l1 - l0) / (u1 - u0), (l2 - l1) / (u2 - u1)
            g2[:, 1:-1] = np.where(both, 2.0 * (s12 - s01) / (u2 - u0), 0.0)
            g1[:, 1:-1] = np.where(both, s01 + 0.5 * g2[:, 1:-1] * (u1 - u0), 0.0)
        return g1, g2

    # -- draws -----------------------------------------------------------------------------------
    def draws(self, n: int, rng: np.random.Generator):
        """``n`` draws from the grid's density - the one its quantiles were computed from and judged by - with the
        linear variables' and the scale's log prior weights: (values, log weights) for the resampling."""
        nodes, sm = self.nodes, self.nodes.sm
        c = rng.choice(self.cell_mass.size, size=n, p=self.cell_mass / self.cell_mass.sum())
        s = self.place(c, rng.uniform(size=n))
        d0 = self.d[c] + s * self.w[c]
        # the other parameter from the lattice of the cell's left or right node, as likely as the point is near it
        right = rng.uniform(size=n) < s
        i = np.where(right, c + 1, c)
        cum = np.cumsum(np.exp(self.share[i]), axis=1)
        cum /= cum[:, -1:]
        j = np.minimum(np.sum(cum < rng.uniform(size=(n, 1)), axis=1), self.J - 1)
        u = truncated_draw(self.a[i, j], self.b[i, j], rng.uniform(size=n))
        q = self.m[i] + self.s[i] * u
        # the linear variables and the scale from their conditionals at both nodes (exact in q: its quadratic),
        # the mean and the residual sum interpolated to the point (a surrogate density from moments interpolated
        # across a wide cell - beyond the first sample - fell 1-2 nats short inside it)
        lp_l, aux_l = nodes.evaluate(self.C[c], self.inside[c], self.d[c], q)
        lp_r, aux_r = nodes.evaluate(self.C[c + 1], self.inside[c + 1], self.d[c + 1], q)
        t = s[:, None]
        mean = (1.0 - t) * aux_l["mean"] + t * aux_r["mean"]
        quad = (1.0 - s) * aux_l["Q"] + s * aux_r["Q"]
        aux = {key: np.where(right.reshape((-1,) + (1,) * (a.ndim - 1)), aux_r[key], a) for key, a in aux_l.items()}
        v, logw = sm.draw(nodes.rows(d0, q), aux, rng, mean=mean, quad=quad)
        logw = np.where(np.isfinite(lp_l) & np.isfinite(lp_r), logw, -np.inf)
        return v, np.where(np.isfinite(logw), logw, -np.inf)


def contact_grid(sm, basins: list, rng: np.random.Generator, n_draws: int, tol: float, rec: dict):
    """The contact grid's weighted draws of the posterior of ``sm`` (a
    :class:`~bayes_ves.inference.quadrature.ScaleMarginal` over d0 and the noise model's quadratic parameter).

    Parameters
    ----------
    sm : ScaleMarginal
    basins : list
        The basins found (``mode`` (P,), ``cov`` (P, P) in the coordinates of ``sm``): where the range of d0 and
        the other parameter's conditionals start.
    rng : numpy.random.Generator
    n_draws : int
        Weighted draws to return (before the resampling).
    tol : float
        The largest change of a reported quantile (in sd) between the last two levels.
    rec : dict
        The path's record, updated in place (levels, their quantile changes, passes over the curve).

    Returns
    -------
    tuple
        ``((values, log weights), "")`` or ``(None, reason)``.
    """
    rec["path"] = "contact-grid"
    try:
        return _run(sm, basins, rng, n_draws, tol, rec), ""
    except _Decline as e:
        return None, str(e)


def _run(sm, basins, rng, n_draws, tol, rec):
    names = list(sm.names)
    i_d, i_q = names.index("d0"), names.index(sm.nm.quadratic)
    top = basins[0]
    sd = np.sqrt(np.diag(top.cov))
    # the three values the quadratic is taken from: inside the prior box (AR(1): rho = 1 has no stationary form)
    dq = float(min(3.0 * sd[i_q], 0.25 * (sm.hi[i_q] - sm.lo[i_q])))
    q0 = float(np.clip(top.mode[i_q], sm.lo[i_q] + dq, sm.hi[i_q] - dq))
    nodes = _Nodes(sm, i_d, i_q, top.mode.copy(), q0, dq, rec)
    d_lo, d_hi = float(sm.lo[i_d]), float(sm.hi[i_d])
    lo = max(min(float(b.mode[i_d]) - 8.0 * math.sqrt(b.cov[i_d, i_d]) for b in basins), d_lo)
    hi = min(max(float(b.mode[i_d]) + 8.0 * math.sqrt(b.cov[i_d, i_d]) for b in basins), d_hi)
    depth = np.unique(sm.mpost.depth)
    # the first level: the sample depths in the range, the range growing until its ends carry no mass
    h0 = RHO_STEPS[0]
    level = None
    cap = math.inf                  # the widest interval between nodes: none before the marginal is seen
    for _ in range(8):
        inner = depth[(depth > lo) & (depth < hi)]
        base = _capped(np.unique(np.concatenate([[lo], inner, [hi]])), cap)
        # a range with few sample depths in it: its intervals split until the first level has MIN_NODES (each time
        # from the range as it is now: a split kept from a narrow first range made 4500 nodes of a grown one)
        split = 0
        while (base.size - 1) * 2**split < MIN_NODES:
            split += 1
        want = _split(base, split)
        if want.size - 1 > MAX_NODES:
            raise _Decline(f"the contact offset's range spans {want.size - 1} intervals between nodes (more than "
                           f"{MAX_NODES}; sample spacings and a cap of an eighth of its sd)")
        new = np.setdiff1d(want, nodes.d)
        # Newton's steps for the frames at every other new node, the mean of its neighbours' between them
        nodes.add(new[::2], float(top.mode[i_q]), float(sd[i_q]))
        nodes.add(new[1::2], float(top.mode[i_q]), float(sd[i_q]), newton=False)
        # nodes of an earlier, narrower range stay; the first level is every other node so far (its cells span two
        # sample spacings, a kink inside each: the next level, every node, is the finer one)
        level = _Level(nodes, h0, (-RHO_WIDTH, RHO_WIDTH), sel=_every_other(nodes.d.size))
        grow_lo = level.lm[0] > np.max(level.lm) - EDGE_NATS and lo > d_lo
        grow_hi = level.lm[-1] > np.max(level.lm) - EDGE_NATS and hi < d_hi
        mean, spread = level.d0_spread()
        # no interval wider than 1/CELLS_PER_SD of the marginal's sd as far as it is seen: beyond the first sample
        # (every point in contact) and between sparse samples the density is smooth, but not straight in its log
        # over microns (a cell from -650 nm to the first sample put a noisy curve's quantiles 0.3-0.9 sd off)
        cap = min(cap, spread / CELLS_PER_SD) if spread > 0 else cap
        if not (grow_lo or grow_hi) and _capped(nodes.d, cap).size == nodes.d.size:
            break
        # out to RANGE_SD of the marginal's sd as far as it is seen (a Laplace sd at the rough mode was 0.43 of it
        # on bench_fit's curves), a quarter of the range at least
        width = hi - lo
        lo = max(min(mean - RANGE_SD * spread, lo - 0.25 * width), d_lo) if grow_lo else lo
        hi = min(max(mean + RANGE_SD * spread, hi + 0.25 * width), d_hi) if grow_hi else hi
    else:
        raise _Decline(f"the contact offset's marginal reaches beyond its range ({level.edge_nats():.1f} nats "
                       f"below its peak at an end; {EDGE_NATS:g} needed)")
    history = []
    prev_q, prev = None, None
    for k, h in enumerate(RHO_STEPS):
        if k == 1:                                       # every node: the cells between neighbouring samples
            level = _Level(nodes, h, prev.u_range())
        elif k:
            # halve the d0 cells that hold the mass (and their rho steps)
            order = np.argsort(-prev.cell_mass)
            held = np.cumsum(prev.cell_mass[order])
            n_keep = int(np.searchsorted(held, 1.0 - PRUNE_MASS)) + 1
            keep = np.zeros(prev.cell_mass.size, dtype=bool)
            keep[order[:n_keep]] = True
            keep[1:] |= keep[:-1].copy()
            keep[:-1] |= keep[1:].copy()
            mids = prev.d[:-1][keep] + 0.5 * prev.w[keep]
            cells = (prev.d.size + mids.size) * round(2 * RHO_WIDTH / h)
            if cells > MAX_CELLS:
                raise _Decline(f"the grid did not converge by its second level (a quantile moved by "
                               f"{history[-1]['quantile_change_sd']:.3f} sd; limit {tol:g}), and the next would take "
                               f"{cells} cells (more than {MAX_CELLS})")
            nodes.add(np.setdiff1d(mids, nodes.d), float(top.mode[i_q]), float(sd[i_q]), newton=False)
            level = _Level(nodes, h, prev.u_range())
        if level.lattice_edge() > LATTICE_EDGE:
            raise _Decline(f"the conditional of {names[i_q]} reaches beyond {RHO_WIDTH:g} of its sds at some "
                           f"contact offsets (its lattice's outer cells hold {level.lattice_edge():.0f} times a "
                           f"normal's share there; limit {LATTICE_EDGE:g})")
        q, sds = level.quantiles(start=prev_q)
        entry = {"rho_step_sd": h, "d0_nodes": int(level.d.size), "cells": int(np.sum(level.valid)),
                 "quantile_change_sd": None}
        if prev_q is not None:
            err = float(np.max(np.abs(q - prev_q) / np.maximum(sds, 1e-300)[:, None]))
            entry["quantile_change_sd"] = err
            history.append(entry)
            if err < tol:
                break
        else:
            history.append(entry)
        prev_q, prev = q, level
    rec.update({"contact_grid": history, "quantile_error_sd": history[-1]["quantile_change_sd"],
                "d0_range": [float(nodes.d[0]), float(nodes.d[-1])], "d0_edge_nats": level.edge_nats()})
    err = history[-1]["quantile_change_sd"]
    if err is None or not err < tol:
        raise _Decline(f"the grid did not converge: the last halving moved a quantile by {err:.3f} sd (limit {tol:g})")
    return level.draws(DRAW_FACTOR * n_draws, rng)


def _subdivided(base: np.ndarray, parts: np.ndarray) -> np.ndarray:
    """The nodes ``base`` with interval i split into ``parts[i]`` equal ones."""
    if np.all(parts == 1):
        return base
    pieces = [base[i] + (base[i + 1] - base[i]) * np.arange(k) / k for i, k in enumerate(parts)]
    return np.concatenate([*pieces, base[-1:]])


def _capped(base: np.ndarray, cap: float) -> np.ndarray:
    """The nodes ``base`` with every interval wider than ``cap`` split into equal ones no wider."""
    return _subdivided(base, np.maximum(np.ceil(np.diff(base) / cap), 1).astype(int))


def _every_other(n: int) -> np.ndarray:
    """Every other index of ``n`` sorted nodes, the last included."""
    return np.unique(np.concatenate([np.arange(0, n, 2), [n - 1]]))


def _split(base: np.ndarray, k: int) -> np.ndarray:
    """The nodes ``base`` with every interval split into ``2^k`` equal ones."""
    return _subdivided(base, np.full(base.size - 1, 2**k))
