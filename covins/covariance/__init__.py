"""Linear covariance analysis: exact discretisation, propagation, budgets."""
