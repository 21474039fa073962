"""Uncertainty of the fit, the zero dynamics and the closed loop, on Dask (issue 13, docs/robust.md).

``robust(frf_path, samples=200, nonlinearity=..., ...)`` → :class:`RobustResult`; the
``recepfl robust`` command writes its ``to_datasets()`` to robust.h5.
"""

from .analysis import METHODS, RobustResult, build_problem, reproduce, robust
from .summary import INTERVAL_LEVEL, LEVELS, Probability, clopper_pearson, interval

__all__ = ["INTERVAL_LEVEL", "LEVELS", "METHODS", "Probability", "RobustResult", "build_problem", "clopper_pearson",
           "interval", "reproduce", "robust"]
