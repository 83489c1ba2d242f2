"""Results: the fit result, read back and checked, its replays and comparisons.

* :mod:`~bayes_ves.results.result` - :class:`~bayes_ves.results.result.FitResult`, its netCDF file and
  summary;
* :mod:`~bayes_ves.results.replay` - the force model and predictions rebuilt from a stored result;
* :mod:`~bayes_ves.results.integrity` - checksums of result files;
* :mod:`~bayes_ves.results.compare` - PSIS-LOO comparison of fits of one curve.

Rule: imports ``physics``, ``models``, ``noise``, ``priors``, ``curves``, ``inference.identify`` and
``inference.states`` (the words of what a fit recorded); never the samplers.
"""
