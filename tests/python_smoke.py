"""Smoke test of recepfl under another Python (``make test-pythons``): import, TOML, read, fit, sweep.

Run as ``PYTHON tests/python_smoke.py`` from the repository root with recepfl installed in that
interpreter; prints one line and exits 0, or raises.
"""

import sys

import numpy as np

import recepfl
from recepfl import tomlfile

assert tomlfile.tomllib.__name__ == ("tomllib" if sys.version_info >= (3, 11) else "tomli")
frf = recepfl.read_frf("sample_data/frf_bin.uff")
modal = recepfl.fit(frf, band=(3, 25), modes=3)
assert np.allclose(modal.fn, [7.59, 11.16, 17.73], rtol=1e-3), modal
nl = recepfl.GapFriction.from_toml("pipelines/gap_rig.toml")
zd = recepfl.zero_dynamics(recepfl.sweep(modal, nl, amplitudes=[20e-6, 1e-3]), actuated=[1], method="exact")
assert zd.stable, zd
print(f"python {sys.version.split()[0]}: recepfl {recepfl.__version__} imports, reads TOML with "
      f"{tomlfile.tomllib.__name__}, fits {modal.fn.size} modes, zero dynamics stable")
