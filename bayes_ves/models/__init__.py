"""Force models, one module each, registered by name.

=========  =====================================================  ================
name       model                                                  amplitudes
=========  =====================================================  ================
tension    tension-based membrane model, every indenter           T0, K_A [N/m]
hertz      Hertz (sphere) / Sneddon (cone) elastic half-space     E [Pa]
=========  =====================================================  ================

A new model is one module with a :class:`~bayes_ves.models.base.ForceModel`
subclass, its parameters in :data:`bayes_ves.priors.parameters.PARAMETERS`, and one
line in :data:`FORCE_MODELS`; the contract tests pick it up from there.
"""

from __future__ import annotations

from bayes_ves.errors import BadValueError
from bayes_ves.models.base import ForceModel, is_sharp_cone
from bayes_ves.models.hertz import HertzModel
from bayes_ves.models.tension import TensionModel
from bayes_ves.physics.indenters import Indenter, indenter_from_dict

__all__ = ["DEFAULT_MODEL", "FORCE_MODELS", "ForceModel", "HertzModel", "TensionModel", "force_model",
           "force_model_from_dict", "is_sharp_cone"]

#: Every force model, by name.
FORCE_MODELS: dict[str, type[ForceModel]] = {m.name: m for m in (TensionModel, HertzModel)}
#: The model fitted unless another is asked for (and of results recorded before the model was).
DEFAULT_MODEL = TensionModel.name


def force_model(name: str, indenter: Indenter, *, angle_free: bool = False, **options) -> ForceModel:
    """The force model ``name`` for ``indenter`` (ValueError naming the choices otherwise);
    ``options`` go to the model (e.g. ``poisson=`` for Hertz)."""
    if name not in FORCE_MODELS:
        raise BadValueError(f"model={name!r}: expected one of {sorted(FORCE_MODELS)}")
    return FORCE_MODELS[name](indenter, angle_free=angle_free, **options)


def force_model_from_dict(d: dict) -> ForceModel:
    """Inverse of :meth:`ForceModel.to_dict`."""
    extra = {"poisson": d["poisson"]} if "poisson" in d else {}
    return force_model(d["name"], indenter_from_dict(d["indenter"]), angle_free=bool(d.get("angle_free", False)),
                       **extra)
