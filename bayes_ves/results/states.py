"""The states a fit records about how it treated its parameters, as enums rather than display strings.

* :class:`PosteriorPath`: what explored the posterior - emcee, or one of the deterministic path's methods
  (:mod:`bayes_ves.inference.quadrature`); ``result.diagnostics["method"]["method"]``.
* :class:`Amplitudes`: how the amplitudes (T0 and K_A, or E) and the baseline were treated -
  sampled, integrated out exactly, or sampled after the integration's importance weights failed;
  ``result.diagnostics["linear"]["method"]``.

Both are :class:`enum.StrEnum`: stored in result files as their plain values, and equal to them, so
files written before these enums existed read back unchanged (:meth:`Amplitudes.of` also maps the
one earlier display value).  What the summary prints is :attr:`PosteriorPath.words` / :attr:`Amplitudes.words`.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["Amplitudes", "PosteriorPath"]


class PosteriorPath(StrEnum):
    """What computed the posterior draws."""

    EMCEE = "emcee"
    GRID = "grid"
    CONTACT_GRID = "contact-grid"
    IMPORTANCE = "importance"
    PROFILE_IMPORTANCE = "profile-importance"
    NESTED_LAPLACE = "nested-laplace"

    @classmethod
    def of(cls, value: str | None) -> PosteriorPath:
        """The path recorded as ``value`` (None or absent: emcee, as in files from before the choice)."""
        return cls.EMCEE if value is None else cls(value)

    @property
    def deterministic(self) -> bool:
        """Computed by the deterministic path (quadrature or importance sampling), not by a chain."""
        return self is not PosteriorPath.EMCEE

    @property
    def words(self) -> str:
        return {PosteriorPath.EMCEE: "emcee", PosteriorPath.GRID: "grid",
                PosteriorPath.CONTACT_GRID: "grid over d0 at the sample depths",
                PosteriorPath.IMPORTANCE: "importance sampling",
                PosteriorPath.PROFILE_IMPORTANCE: "importance sampling on a profile of d0",
                PosteriorPath.NESTED_LAPLACE: "nested Laplace importance sampling"}[self]


class Amplitudes(StrEnum):
    """How the amplitudes and the baseline were treated."""

    SAMPLED = "sampled"
    INTEGRATED = "integrated"
    #: The exact integration's importance weights failed (a posterior pressing on a prior bound): the
    #: amplitudes were sampled directly instead.
    FELL_BACK = "fell-back"

    @classmethod
    def of(cls, value: str | None) -> Amplitudes:
        """The state recorded as ``value`` (files before this enum wrote the fallback in words)."""
        if value is None:
            return cls.SAMPLED
        return cls.FELL_BACK if value == "sampled (integration fell back)" else cls(value)

    @property
    def words(self) -> str:
        return {Amplitudes.SAMPLED: "sampled", Amplitudes.INTEGRATED: "integrated out exactly",
                Amplitudes.FELL_BACK: "sampled (integration fell back)"}[self]
