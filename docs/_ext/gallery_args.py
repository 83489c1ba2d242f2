"""Helpers sphinx-gallery imports by name (``gallery_args.reset_argv``, ``gallery_args.ExampleOrder``).

They live in a module, not in ``conf.py``, so that the gallery configuration stays
plain, picklable data (Sphinx caches its configuration).
"""

from __future__ import annotations

from pathlib import Path

#: Gallery order (file names in ``examples/``); files not listed follow in alphabetical order.
ORDER = [
    "forward_model.py",
    "fit_one_curve.py",
    "instrument_file.py",
    "real_curves.py",
    "noise_models.py",
    "tension_vs_hertz.py",
    "force_map.py",
    "bare_vs_actin.py",
    "write_report.py",
]

#: Command-line arguments of each example in the gallery build: small and fast; outputs
#: go under docs/_build/gallery-output (never into examples/, the examples' working directory).
_ARGS = {
    "forward_model.py": lambda out: ["--out", str(out / "fig2_forward_model.png")],
    "bare_vs_actin.py": lambda out: ["--out", str(out), "--points", "400", "--draws", "300"],
    "write_report.py": lambda out: ["--out", str(out), "--points", "250"],
}


def reset_argv(gallery_conf, script_vars) -> list[str]:
    """sys.argv[1:] for one example: ``--out`` into the build folder (and small sizes)."""
    src = Path(script_vars["src_file"])
    out = Path(gallery_conf["src_dir"]) / "_build" / "gallery-output" / src.stem
    make = _ARGS.get(src.name, lambda out: ["--out", str(out)])
    return make(out)


class ExampleOrder:
    """Sort key for ``within_subsection_order``: the order of :data:`ORDER`."""

    def __init__(self, src_dir):
        self.src_dir = src_dir

    def __call__(self, filename: str):
        name = Path(filename).name
        return (ORDER.index(name), name) if name in ORDER else (len(ORDER), name)

    def __repr__(self) -> str:
        return f"<{type(self).__name__}>"
