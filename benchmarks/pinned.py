"""Set-up shared by the fit benchmarks; import it first, before numpy.

BLAS pinned to one thread (the environment is read when numpy loads; the benchmarks also pin it
with threadpoolctl around the timing, for ``make bench`` where numpy is already loaded), and the
repository, ``benchmarks/`` and ``tests/`` (the peer references) importable.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
for folder in (HERE.parent / "tests", HERE.parent, HERE):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
