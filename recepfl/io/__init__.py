"""Hammer-test data in: UFF58 (FRF or time sets), CSV → the receptance matrix of ``frf.h5``.

What is read (DESIGN.md "Import rules" and point 1):

* **UFF58 FRF sets** (function type 4, ascii or binary 58b, through :mod:`recepfl.uff`). The
  ordinate specific data type says what was measured: 8 displacement (receptance, kept as
  is), 11 velocity (mobility Y, H = Y/(iω)), 12 acceleration (accelerance A, H = −A/ω²); the
  denominator must be 13 (force). The 0 Hz line is dropped when A or Y are converted.
  Coherence sets (function type 6) of the same response/reference pair are kept.
* **UFF58 time sets** (function type 1) of force (ordinate 13) and responses, several hits:
  :func:`h1_estimate` applies a force window and an optional exponential window e^{−σ_w t}
  (to force and responses alike, so the windowed FRF is exactly H(σ_w + iω): every pole moves
  by −σ_w, which the fit corrects), averages the hits per excitation DOF into the H1 estimate
  H1 = Σ X F* / Σ |F|² and the coherence γ² = |Σ X F*|² / (Σ|F|² Σ|X|²). It warns on double
  hits, overloaded (clipped) channels and responses that have not decayed.
* **CSV** in the layout of ``docs/import.md`` (:func:`write_csv` / :func:`read_csv`).

Records map to DOFs through a :class:`DofMap` (``NODE:DIR=DOF``; without one, DOF = node
number when all records share one direction). Direction codes are signed: −3 is Z−, and
the channel changes sign. A record the map does not cover is an error naming it (unless
``ignore_unmapped``); several files merge into one matrix; a missing entry is an error naming
it unless reciprocity (H_ij = H_ji) fills it; frequency axes must agree unless ``resample``.

The package, one module per responsibility (every name below is importable from
``recepfl.io`` as before the split):

===========  ==================================================================================
options      :class:`ImportOptions` (the options of ``recepfl import``) and :class:`DofMap`
record       one record's checks (numbers, axis, values), its SI unit factor and force sign
importer     files → records → entries → matrix (:func:`import_files`), the UFF58 FRF sets
timerecords  H1 from time records: hits, windows, warnings (:func:`h1_estimate`)
assemble     entries → the receptance matrix :class:`FrfMatrix` (:func:`assemble`)
csvfile      recepfl's CSV layout (:func:`write_csv`, :func:`read_csv`; :func:`csv_header`,
             :func:`csv_quantity`, :func:`csv_table`, shared with the stepped-sine CSV)
===========  ==================================================================================
"""

from .assemble import QUANTITY, Entry, FrfMatrix, assemble, receptance_factor, to_receptance
from .csvfile import csv_header, csv_quantity, csv_table, read_csv, write_csv
from .importer import describe_file, import_files, read_file, read_records
from .options import DofMap, ImportOptions
from .record import strict_number
from .timerecords import force_window, group_hits, h1_estimate, hit_warnings

__all__ = [
    "QUANTITY", "DofMap", "Entry", "FrfMatrix", "ImportOptions", "assemble", "csv_header", "csv_quantity",
    "csv_table", "describe_file",
    "force_window", "group_hits", "h1_estimate", "hit_warnings", "import_files", "read_csv", "read_file",
    "read_records", "receptance_factor", "strict_number", "to_receptance", "write_csv",
]
