"""Curves in: the force-curve container and everything that makes one.

* :mod:`~bayes_ves.curves.curve` - :class:`~bayes_ves.curves.curve.ForceCurve`, the container;
* :mod:`~bayes_ves.curves.units` - quantities with units (``11.4um``, ``20pN``);
* :mod:`~bayes_ves.curves.binning` - the one binning rule (``--points``, the default cap);
* :mod:`~bayes_ves.curves.text` - plain-text files in and out;
* :mod:`~bayes_ves.curves.afm` - instrument files through afmformats;
* :mod:`~bayes_ves.curves.preprocess` - raw height and force to a curve (tip correction, baseline, contact);
* :mod:`~bayes_ves.curves.loading` - :func:`~bayes_ves.curves.loading.load_curve`, by file type;
* :mod:`~bayes_ves.curves.simulate` - synthetic curves, clean and real-like;
* :mod:`~bayes_ves.curves.demo` - the bundled demo curve (``bayes_ves/data``).

Rule: imports ``physics`` (forces for simulated curves, indenters), ``errors``, ``fileio``, ``_validation``.
"""
