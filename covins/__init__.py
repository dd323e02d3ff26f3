"""covins: inertial-navigation error analysis.

Flight profiles (:mod:`covins.profile`), and, in later releases, INS error
models, exact linear covariance propagation, error budgets and sensitivities.
Internally everything is SI (m, s, rad); units appear only at the boundary
(:mod:`covins.units`, file loaders, reports).
"""

__version__ = "0.1.0"
