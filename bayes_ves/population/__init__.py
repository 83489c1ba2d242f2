"""Population: pooling vesicles into groups and comparing the groups.

* :mod:`~bayes_ves.population.hierarchy` - the hierarchical model's layout and hyperpriors;
* :mod:`~bayes_ves.population.pooling` - :func:`~bayes_ves.population.pooling.pool` (two-stage and joint);
* :mod:`~bayes_ves.population._joint`, :mod:`~bayes_ves.population._pool_kernel` - the joint model and the
  fused two-stage kernel;
* :mod:`~bayes_ves.population.groups` - group files matched to results.

Rule: imports ``results``, ``inference`` (engine, importance sampling) and below.
"""
