"""Checksums of result files: a damaged file is refused, never read as data.

:func:`datatree_checksum` hashes every array of every group of a DataTree -
its group, name, dtype, shape and bytes - and the JSON attributes that hold
the result's records, in a fixed order.  Results store it in the root
attribute ``checksum`` when written and :func:`verify` compares it when read.
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["CHECKSUM_ATTR", "RECORD_ATTRS", "datatree_checksum", "verify"]

#: Root attribute holding the checksum.
CHECKSUM_ATTR = "checksum"
#: Root attributes covered by the checksum (the result's records).
RECORD_ATTRS = ("priors", "settings", "summary", "diagnostics", "warnings")


def datatree_checksum(dt) -> str:
    """``sha256:<hex>`` over the arrays and record attributes of an xarray DataTree."""
    h = hashlib.sha256()
    for key in RECORD_ATTRS:
        h.update(f"attr:{key}=".encode())
        h.update(str(dt.attrs.get(key, "")).encode())
    for node in sorted(dt.subtree, key=lambda n: n.path):
        ds = node.to_dataset()
        for name in sorted(list(ds.data_vars) + list(ds.coords)):
            a = np.ascontiguousarray(ds[name].values)
            h.update(f"{node.path}/{name}:{a.dtype.str}:{a.shape}".encode())
            if a.dtype.kind in "OUS":
                h.update(repr(a.tolist()).encode())
            else:
                h.update(a.tobytes())
    return "sha256:" + h.hexdigest()


def verify(dt, path) -> None:
    """Raise :class:`bayes_ves.errors.ResultFileError` naming ``path`` if the checksum differs.

    Files written before checksums were recorded carry none and pass.
    """
    from bayes_ves.errors import ResultFileError

    stored = dt.attrs.get(CHECKSUM_ATTR)
    if stored is None:
        return
    actual = datatree_checksum(dt)
    if actual != stored:
        raise ResultFileError(f"{path} is damaged: its checksum does not match its contents (stored {stored[:19]}..., "
                              f"computed {actual[:19]}...); refit the curve or restore the file from a backup")
