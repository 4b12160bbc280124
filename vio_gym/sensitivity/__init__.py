"""Global sensitivity of an estimator to its perturbations: Morris and Sobol' (SALib)."""
