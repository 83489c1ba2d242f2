"""Inference: from a curve and a model to posterior draws with their diagnostics.

* :mod:`~bayes_ves.inference.config` - what is fitted (ModelSpec) and how (SamplerSettings);
* :mod:`~bayes_ves.models.likelihood` - the log-posterior of every parameter;
* :mod:`~bayes_ves.inference.marginal` - the amplitudes and the baseline integrated out exactly;
* :mod:`~bayes_ves.inference.linear`, :mod:`~bayes_ves.inference.signal_checks` - the start (contact scan)
  and whether the curve carries a signal;
* :mod:`~bayes_ves.inference.quadrature`, :mod:`~bayes_ves.inference.importance`,
  :mod:`~bayes_ves.inference._finite_differences` - the deterministic path;
* :mod:`~bayes_ves.inference.engine` - the emcee engine and its convergence rule;
* :mod:`~bayes_ves.inference.sampling` - :func:`~bayes_ves.inference.sampling.fit`, which chooses the path;
* :mod:`~bayes_ves.inference.posterior`, :mod:`~bayes_ves.inference.checks`,
  :mod:`~bayes_ves.results.identify`, :mod:`~bayes_ves.results.states` - result assembly, model
  checks, what the data determine, and the recorded states.

Rule: imports ``physics``, ``models``, ``noise``, ``priors``, ``curves`` and ``results`` (the container it
fills); the engine sees only a log-probability callable.
"""
