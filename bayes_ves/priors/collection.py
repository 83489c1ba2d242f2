"""The priors of one fit: a named collection of :mod:`~bayes_ves.priors.distributions`.

The sampler works in ``log10`` of the positive scale parameters (see
:data:`bayes_ves.priors.parameters.PARAMETERS`); :meth:`Prior.logpdf_log10` gives the
density there, Jacobian included.  The default priors, and why, are documented
in :mod:`bayes_ves.priors.parameters`, which declares every parameter once;
:func:`default_priors` assembles them for one curve.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

from bayes_ves.errors import BadNameError, BadValueError
from bayes_ves.priors.distributions import Fixed, LogUniform, Normal, Prior, Uniform, prior_from_dict
from bayes_ves.priors.parameters import PARAMETERS, RADIUS_RANGE_M

__all__ = [
    "RADIUS_UNMEASURED",
    "Fixed",
    "LogUniform",
    "Normal",
    "Prior",
    "Priors",
    "Uniform",
    "prior_from_dict",
]

#: Default prior of the vesicle radius when it was not measured [m].
RADIUS_UNMEASURED = LogUniform(*RADIUS_RANGE_M)


class Priors(Mapping):
    """The priors of one fit, by parameter name (a read-only mapping).

    ``Priors(T0=LogUniform(1e-6, 0.1), K_A=..., d0=..., sigma=..., radius=Fixed(1e-5))``;
    a parameter given as ``None`` (or not given) is absent from the model.  Names are
    those of :data:`bayes_ves.priors.parameters.PARAMETERS`; ``priors.T0`` is ``priors["T0"]``,
    and ``None`` for an absent parameter of the table.
    """

    __slots__ = ("_priors",)

    def __init__(self, mapping: Mapping | None = None, /, **priors: Prior | None) -> None:
        items = {**dict(mapping or {}), **priors}
        unknown = sorted(set(items) - set(PARAMETERS))
        if unknown:
            raise BadValueError(f"unknown parameter(s) {unknown} in Priors; the parameters are {sorted(PARAMETERS)}")
        out = {}
        for name in PARAMETERS:                     # the table's order
            p = items.get(name)
            if p is None:
                continue
            if not isinstance(p, Prior):
                raise BadValueError(f"the prior of {name} must be a bayes_ves Prior (Uniform, LogUniform, "
                                    f"Normal, Fixed), got {p!r}")
            out[name] = p
        object.__setattr__(self, "_priors", out)

    def __setattr__(self, name, value):
        raise BadNameError("Priors is immutable: use priors.replace(name=prior)")

    def __getitem__(self, name: str) -> Prior:
        return self._priors[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._priors)

    def __len__(self) -> int:
        return len(self._priors)

    def __getattr__(self, name: str) -> Prior | None:
        if name.startswith("_"):
            raise BadNameError(name)
        if name in PARAMETERS:
            return self._priors.get(name)
        raise BadNameError(f"no parameter {name!r}; the parameters are {sorted(PARAMETERS)}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Priors) and self._priors == other._priors

    def __hash__(self) -> int:
        return hash(tuple(self._priors.items()))

    def __repr__(self) -> str:
        return "Priors(" + ", ".join(f"{k}={v!r}" for k, v in self._priors.items()) + ")"

    def replace(self, **changes: Prior | None) -> Priors:
        """A copy with some priors replaced (``None`` removes a parameter)."""
        return Priors({**self._priors, **changes})

    def to_dict(self) -> dict:
        """Plain-dict record (JSON-able), inverse of :meth:`from_dict`."""
        return {k: v.to_dict() for k, v in self._priors.items()}

    @classmethod
    def from_dict(cls, d: Mapping) -> Priors:
        return cls({k: (None if v is None else prior_from_dict(v)) for k, v in d.items()})
