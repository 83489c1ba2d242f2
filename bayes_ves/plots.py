"""Plots.  Each function takes an optional matplotlib ``ax`` (or ``fig``) and returns it.

matplotlib is imported inside the functions so that importing bayes_ves
stays cheap and works without a display.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_outline"]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def plot_outline(shape, *, ax=None, index=None, mirror: bool = True, indenter: bool = True,
                 unit: float = 1e-6, **line_kw):
    """Draw the vesicle outline of a :class:`~bayes_ves.solver.Shape`.

    Parameters
    ----------
    shape : Shape
        From :func:`bayes_ves.solve_shape`.
    ax : matplotlib Axes, optional
    index : int, optional
        Which depth, when ``shape`` holds several.
    mirror : bool
        Draw both halves (r < 0 mirrored).
    indenter : bool
        Draw the indenter's profile above the contact.
    unit : float
        Length unit of the axes [m] (default µm).
    **line_kw
        Passed to ``ax.plot`` for the outline.

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = _axes(ax)
    r, z = shape.contour(600, index=index)
    r, z = r / unit, z / unit
    if mirror:
        r = np.concatenate([-r[::-1], r])
        z = np.concatenate([z[::-1], z])
    line_kw.setdefault("lw", 1.5)
    ax.plot(r, z, **line_kw)
    if indenter:
        sel = () if index is None else index
        h = float(shape.tip_height[sel])
        R0 = float(shape.R_0[sel])
        rmax = min(R0 * 0.6, shape.indenter.max_profile_radius())
        rr = np.linspace(-rmax, rmax, 401)
        zz = shape.indenter.profile_height(np.abs(rr))
        keep = zz <= 0.4 * R0                     # draw only the tip's end
        ax.plot(rr[keep] / unit, (h + zz[keep]) / unit, color="0.4", lw=1.0, ls="--")
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("r [µm]" if unit == 1e-6 else "r")
    ax.set_ylabel("z [µm]" if unit == 1e-6 else "z")
    return ax
