"""The public API of recepfl: objects in, objects out, the paper's names.

Every name here is also an attribute of :mod:`recepfl` (imported lazily there). One module per
stage; each result object holds its stage file of the contract in memory (``to_h5`` /
``from_h5``), has a short ``repr`` and draws the report's figure for it with ``plot(ax=None)``.
"""

from .base import StageResult
from .control import Controller, design
from .frf import FRFMatrix, read_frf
from .identify import IdentifiedNonlinearity, identify
from .modal import ModalFit, fit
from .robust import Robustness, robust
from .simulate import ClosedLoopResult, simulate
from .sweep import GapFriction, Sweep, sweep
from .zerodyn import ZeroDynamics, zero_dynamics

__all__ = ["StageResult", "FRFMatrix", "read_frf", "ModalFit", "fit", "GapFriction", "Sweep", "sweep",
           "ZeroDynamics", "zero_dynamics", "Controller", "design", "ClosedLoopResult", "simulate",
           "IdentifiedNonlinearity", "identify", "Robustness", "robust"]
