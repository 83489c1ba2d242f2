"""The compiled kernels: whether they run, and the one switch that turns them off.

numba is optional (``pip install bayes_ves[fast]``).  Where it is installed, three modules fuse their
hot loops into compiled kernels: the forward model and the exact amplitude integration
(:mod:`bayes_ves.physics._kernels`), the Gaussian-process likelihood (:mod:`bayes_ves.noise._gp_kernel`)
and the pooling's per-vesicle terms (:mod:`bayes_ves.population._pool_kernel`); the AR(1) noise draws'
recursion (:mod:`bayes_ves.noise.ar1`) and the CDF of the deterministic grids' normal mixtures
(:mod:`bayes_ves.inference.cells`) are two more small loops.  Each has a numpy (or
celerite2) path with the same arithmetic, and the two are tested against each other.

Which path runs is decided here, in one place:

* numba is used when it imports and the environment variable ``BAYES_VES_NO_NUMBA`` is unset, empty,
  ``0``, ``false``, ``no`` or ``off`` (``BAYES_VES_NO_NUMBA=1`` before the import: numba is never imported);
* :func:`disabled` turns the compiled kernels off for a block of code, for checks or to rule them out
  when a result looks wrong;
* :func:`enabled` says whether they run now.

    >>> from bayes_ves import compiled
    >>> with compiled.disabled():
    ...     assert not compiled.enabled()

The kernels are compiled on their first call and cached on disk (numba's ``cache=True``), so the first
fit of a new installation takes a few seconds longer.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

__all__ = ["INSTALLED", "KEEP_VALUES", "disabled", "enabled", "numba"]


#: Values of ``BAYES_VES_NO_NUMBA`` that leave numba on (any other value turns it off; case is ignored).
KEEP_VALUES = ("", "0", "false", "no", "off")


def _import_numba() -> ModuleType | None:
    if os.environ.get("BAYES_VES_NO_NUMBA", "").strip().lower() not in KEEP_VALUES:
        return None
    try:
        import numba as module
    except ImportError:  # pragma: no cover - depends on the environment
        return None
    return module


#: The numba module, or None where it is not installed or ``BAYES_VES_NO_NUMBA`` is set: the kernel
#: modules define their compiled functions only when it is not None.
numba: ModuleType | None = _import_numba()

#: Whether the compiled kernels exist in this process (numba importable, not turned off by the environment).
INSTALLED: bool = numba is not None

_state = {"on": INSTALLED}


def enabled() -> bool:
    """Whether the compiled kernels run now: installed, and not inside :func:`disabled`."""
    return _state["on"]


@contextmanager
def disabled() -> Iterator[None]:
    """Run the enclosed block on the numpy (and celerite2) paths; the kernels' state is restored after.

    Not thread-safe: it switches the whole process.
    """
    before = _state["on"]
    _state["on"] = False
    try:
        yield
    finally:
        _state["on"] = before
