"""The physics: the exact membrane solver and what is built on it, free of statistics.

* :mod:`~bayes_ves.physics.indenters` - cone, sphere, flat plate (every axisymmetric tip);
* :mod:`~bayes_ves.physics.solver` - the exact shape and force of the tension-based model
  (Schäfer et al. 2015, corrected as in DESIGN.md);
* :mod:`~bayes_ves.physics._family` - the shape family the solver shoots over;
* :mod:`~bayes_ves.physics.forward` - universal tables of the solver, interpolated (as fast as np.interp);
* :mod:`~bayes_ves.physics._kernels` - the fused numba kernels of the forward model;
* :mod:`~bayes_ves.physics.reductions` - the sums over residuals the noise models ask the kernels for.

Rule: imports only ``errors``, ``_validation`` and itself; never the statistics layers.
"""
