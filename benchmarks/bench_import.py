"""Import of a large UFF58 file (100 FRFs × 8192 lines) against reading it with pyuff alone.

recepfl's import = one read of the file, structure check (delimiters, value counts) + pyuff's
dataset 58 parser on the checked bytes + unit/sign handling, conversion to receptance, assembly
of the 10 × 10 matrix and its magnitude check + writing frf.h5 (the input's SHA-256 from the
bytes read).
The baseline is ``pyuff.UFF(path).read_sets()``, the part every importer built on pyuff pays.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import cpu_ratio, load, peak_rss, ratio  # noqa: E402

N_DOF = 10        # 10 × 10 = 100 FRFs
LINES = 8192


def _make_file(folder: Path, binary: bool, n_dof: int = N_DOF) -> Path:
    from recepfl import uff

    rng = np.random.default_rng(0)
    df = 0.01
    freq = df * np.arange(1, LINES + 1)
    sets = []
    for o in range(1, n_dof + 1):
        for i in range(1, n_dof + 1):
            poles = -0.5 + 2j * np.pi * (5 + 8 * rng.random(3))
            s = 2j * np.pi * freq
            A = (s ** 2) * np.sum(1 / (s[:, None] - poles) + 1 / (s[:, None] - np.conj(poles)), axis=1)
            sets.append(uff.dataset_58(func_type=4, data=A, abscissa_min=df, abscissa_inc=df, rsp_node=o,
                                       rsp_dir=3, ref_node=i, ref_dir=3, ordinate=12, denominator=13,
                                       binary=binary))
    return uff.write(folder / f"large_{n_dof}_{'bin' if binary else 'ascii'}.uff", sets)


RSS_CODE = """
from recepfl import io, store
matrix = io.import_files([{path!r}])
store.write({out!r}, "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), inputs=[{path!r}], command="bench",
            digests=matrix.input_sha256)
"""


def main() -> str:
    import pyuff

    from recepfl import io, store

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for binary in (True, False):
            path = _make_file(folder, binary)
            out = folder / "frf.h5"

            def recepfl_import():
                io.import_files([path])

            def recepfl_import_and_write():
                matrix = io.import_files([path])
                store.write(out, "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), inputs=[path],
                            command="bench", digests=matrix.input_sha256)

            def pyuff_only():
                pyuff.UFF(str(path)).read_sets()

            repeat = 5 if binary else 3
            load_now = load()
            tc, tb, r = ratio(recepfl_import, pyuff_only, repeat=repeat)
            tw, tb2, rw = ratio(recepfl_import_and_write, pyuff_only, repeat=repeat)
            cw, cb, rc = cpu_ratio(recepfl_import_and_write, pyuff_only, repeat=repeat)
            size = path.stat().st_size / 1e6
            rows.append(f"| {'58b binary' if binary else 'ascii'} | {size:.1f} MB | {min(tb, tb2):.3f} s | "
                        f"{tc:.3f} s | {r:.2f}× | {tw:.3f} s | **{rw:.2f}×** | {cw:.3f} s / {cb:.3f} s = "
                        f"**{rc:.2f}×** | {load_now:.1f} |")
        rss = []
        for n_dof in (N_DOF, 2 * N_DOF):
            path = _make_file(folder, True, n_dof)
            load_now = load()
            wall, mb = peak_rss(RSS_CODE.format(path=str(path), out=str(folder / "rss.h5")))
            rss.append(f"| {n_dof}×{n_dof} FRFs × {LINES} lines, 58b ({path.stat().st_size / 1e6:.0f} MB) | "
                       f"{wall:.2f} s | **{mb:.0f} MB** | {load_now:.1f} |")
    return "\n".join([
        "## import: UFF58, 100 FRFs × 8192 lines (aim: import with the write ≤ 1.5× pyuff alone)", "",
        "`io.import_files` (structure and truncation check, pyuff parse, unit/sign handling, receptance",
        "conversion, 10×10 assembly) against `pyuff.UFF(path).read_sets()` on the same file, best of",
        "interleaved repeats; the last two columns add writing frf.h5 (store.write, uncompressed), which",
        "is what `recepfl import` does on top; the CPU column is the same pair in CPU time of the process",
        "(all threads: the input's SHA-256 is computed from the bytes read, in a second thread while they",
        "are parsed), which a loaded machine inflates less than the wall time. Load average beside each",
        "row (shared machine).", "",
        "| file | size | pyuff read_sets | recepfl import | ratio | + frf.h5 write | ratio | CPU, import + write / pyuff | load |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows, "",
        "Peak memory of import + frf.h5 write at two sizes, each in a fresh process (imports included):", "",
        "| file | wall | peak RSS | load |",
        "| --- | --- | --- | --- |",
        *rss,
    ])


if __name__ == "__main__":
    print(main())
