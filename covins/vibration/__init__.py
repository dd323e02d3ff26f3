"""Vibration: environments and their exact effect on the covariance."""

from covins.vibration.environment import ToneEnvironment, load_environment
from covins.vibration.rectification import (mean_square_products, phase_difference_rate,
                                            rectified_products, with_vibration)

__all__ = ["ToneEnvironment", "load_environment", "mean_square_products",
           "phase_difference_rate", "rectified_products", "with_vibration"]
