"""Parameters and priors: every parameter declared once, its distributions, and a fit's set of priors.

* :mod:`~bayes_ves.priors.parameters` - :data:`~bayes_ves.priors.parameters.PARAMETERS`: units, sampling
  variable, default prior of every parameter;
* :mod:`~bayes_ves.priors.distributions` - the prior distributions (names, units, bounds);
* :mod:`~bayes_ves.priors.collection` - :class:`~bayes_ves.priors.collection.Priors`, the priors of one fit.

Rule: imports ``errors`` and ``curves.units`` only.
"""
