"""The catalogue of bad inputs: every command refuses each one cleanly (docs/errors.md).

For every case: the exit code (1 for bad data, 2 for a malformed option), for exit 1 exactly one
stderr line starting ``error:`` (the last; progress lines may precede it, no raw warnings), no output file, no litter beside it, and every input untouched
(SHA-256 of the whole input folder before and after). In-process through click's CliRunner; the
inputs are made once per module from the contract fixtures and small hand-written files.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

import contract_fixtures as cf
from recepfl.cli import main

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "pipelines" / "gap_rig.toml"
MATRIX = ROOT / "pipelines" / "test_matrix.toml"


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------
def _csv_text(freq=None, re_=None, coh=None, meta=("# recepfl-csv 1", "# quantity = receptance",
                                                   "# window_decay = 0.0")):
    freq = np.linspace(1.0, 30.0, 59) if freq is None else freq
    omega = 2 * np.pi * np.asarray(freq, float)
    H = 1.0 / (2500.0 - 1.4 * omega ** 2 + 0.7j * omega) if re_ is None else re_
    coh = np.full(len(freq), 0.99) if coh is None else coh
    rows = [f"{float(f)!r},{float(np.real(h))!r},{float(np.imag(h))!r},{float(c)!r}" for f, h, c in zip(freq, H, coh)]
    return "\n".join([*meta, "freq_hz,re(1:+3/1:+3),im(1:+3/1:+3),coh(1:+3/1:+3)", *rows]) + "\n"


def _good_rows():
    return _csv_text().splitlines()


def _replace_row(k: int, text: str):
    lines = _good_rows()
    lines[4 + k] = text
    return "\n".join(lines) + "\n"


BAD_CSV = {
    "decay_comma": _csv_text(meta=("# recepfl-csv 1", "# quantity = receptance", "# window_decay = 0,0936")),
    "decay_text": _csv_text(meta=("# recepfl-csv 1", "# quantity = receptance", "# window_decay = abc")),
    "decay_negative": _csv_text(meta=("# recepfl-csv 1", "# quantity = receptance", "# window_decay = -0.1")),
    "decay_inf": _csv_text(meta=("# recepfl-csv 1", "# quantity = receptance", "# window_decay = inf")),
    "decay_nan": _csv_text(meta=("# recepfl-csv 1", "# quantity = receptance", "# window_decay = nan")),
    "quantity_unknown": _csv_text(meta=("# recepfl-csv 1", "# quantity = force", "# window_decay = 0")),
    "no_header_row": "# recepfl-csv 1\n# quantity = receptance\n",
    "first_column": _csv_text().replace("freq_hz,", "hz,"),
    "bad_column_name": _csv_text().replace("coh(1:+3/1:+3)", "cohx(1:+3/1:+3)"),
    "no_im_column": "\n".join(l.rsplit(",", 2)[0] + "," + l.rsplit(",", 1)[1] if i >= 3 else l
                              for i, l in enumerate(_good_rows())).replace(",im(1:+3/1:+3)", "") + "\n",
    "no_rows": "\n".join(_good_rows()[:4]) + "\n",
    "text_value": _replace_row(3, "2.0,abc,0.0,0.9"),
    "nan_value": _replace_row(3, "2.0,nan,0.0,0.9"),
    "inf_value": _replace_row(3, "2.0,inf,0.0,0.9"),
    "short_row": _replace_row(3, "2.0,1e-4,0.0"),
    "long_row": _replace_row(3, "2.0,1e-4,0.0,0.9,1.0"),
    "unsorted": _csv_text(freq=np.r_[np.linspace(1, 10, 10), 5.0, np.linspace(11, 30, 20)]),
    "duplicate": _csv_text(freq=np.r_[np.linspace(1, 10, 10), 10.0, np.linspace(11, 30, 20)]),
    "negative_freq": _csv_text(freq=np.linspace(-1, 30, 40)),
    "coherence_7_5": _csv_text(coh=np.r_[np.full(20, 0.99), 7.5, np.full(38, 0.99)]),
    "coherence_negative": _csv_text(coh=np.r_[np.full(20, 0.99), -0.1, np.full(38, 0.99)]),
    "coherence_1e308": _csv_text(coh=np.r_[np.full(20, 0.99), 1e308, np.full(38, 0.99)]),
    "spike_1e3": None, "spike_1e30": None, "spike_1e305": None,
    "single_line": _csv_text(freq=np.array([5.0])),
    "binary_garbage": b"\x00\xff\xfe garbage \x81\x82",
    "empty": "",
}


def _spiky(factor):
    freq = np.linspace(1.0, 30.0, 59)
    omega = 2 * np.pi * freq
    H = 1.0 / (2500.0 - 1.4 * omega ** 2 + 0.7j * omega)
    H[30] *= factor
    return _csv_text(freq=freq, re_=H)


BAD_CSV.update({"spike_1e3": _spiky(1e4), "spike_1e30": _spiky(1e30), "spike_1e305": _spiky(1e305)})


def _uff_variants(good: str) -> dict[str, str]:
    """Text mutations of a small ascii UFF58 FRF file (one set)."""
    lines = good.splitlines()
    # record 7 (line 9 of the set: data type, points, even, xmin, dx)
    rec7 = next(i for i, l in enumerate(lines) if i > 2 and len(l.split()) >= 5 and "E" in l.upper()
                and l.split()[0] in ("5", "6"))
    fields = lines[rec7].split()

    def with_rec7(dx):
        out = list(lines)
        out[rec7] = f"{int(fields[0]):10d}{int(fields[1]):10d}{int(fields[2]):10d}{float(fields[3]):13.5e}{dx:13.5e}" \
                    + "".join(f"{float(v):13.5e}" for v in fields[5:])
        return "\n".join(out) + "\n"

    id2 = 3  # line index of id2 (after "-1", "58", id1)
    variants = {
        "uff_dx_zero": with_rec7(0.0),
        "uff_dx_negative": with_rec7(-0.5),
        "uff_sigma_w_bad": "\n".join(l if i != id2 else "sigma_w=0,0936" for i, l in enumerate(lines)) + "\n",
        "uff_sigma_w_text": "\n".join(l if i != id2 else "sigma_w=abc" for i, l in enumerate(lines)) + "\n",
        "uff_sigma_w_negative": "\n".join(l if i != id2 else "sigma_w=-1" for i, l in enumerate(lines)) + "\n",
        "uff_truncated": "\n".join(lines[: len(lines) // 2]) + "\n",
        "uff_no_close": "\n".join(lines[:-1]) + "\n",
        "uff_not_uff": "hello\nworld\n",
        "uff_nan_value": "\n".join(lines[:-3] + [lines[-3][:-13] + f"{'NaN':>13}"] + lines[-2:]) + "\n",
        "uff_garbage_value": "\n".join(lines[:-3] + [lines[-3][:-13] + f"{'1.2.3E+00':>13}"] + lines[-2:]) + "\n",
        "uff_huge_value": "\n".join(lines[:-3] + [lines[-3][:-13] + f"{'1.0E+305':>13}"] + lines[-2:]) + "\n",
    }
    return variants


def _good_uff(folder: Path) -> Path:
    from recepfl import uff

    freq = np.linspace(0.0, 30.0, 61)
    omega = 2 * np.pi * freq
    H = 1.0 / (2500.0 - 1.4 * omega ** 2 + 0.7j * omega)
    dset = uff.dataset_58(func_type=uff.FUNC_FRF, data=H, abscissa_min=0.0, abscissa_inc=0.5, rsp_node=1,
                          rsp_dir=3, ref_node=1, ref_dir=3, ordinate=uff.DISPLACEMENT, denominator=uff.FORCE,
                          id2="NONE")
    return uff.write(folder / "good.uff", [dset])


def _edit_h5(src: Path, dst: Path, edit) -> Path:
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as h5:
        edit(h5)
    return dst


def _set(name, value):
    def edit(h5):
        del h5[name]
        h5[name] = value
    return edit


def _attr(group, name, value):
    def edit(h5):
        h5[group].attrs[name] = value
    return edit


@pytest.fixture(scope="module")
def files(tmp_path_factory, rig, exact_modal):
    folder = tmp_path_factory.mktemp("inputs")
    paths = {k: Path(v) for k, v in cf.write_study(folder / "build", rig, exact_modal,
                                                    kinds=("frf", "modal", "sweep", "zerodyn")).items()}
    paths["build"] = folder / "build"
    paths["rig"] = folder / "rig.toml"
    paths["rig"].write_text(RIG.read_text())
    paths["good_csv"] = folder / "good.csv"
    paths["good_csv"].write_text(_csv_text())
    for name, text in BAD_CSV.items():
        path = folder / f"{name}.csv"
        (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
        paths[name] = path
    good = _good_uff(folder)
    paths["good_uff"] = good
    for name, text in _uff_variants(good.read_text()).items():
        paths[name] = folder / f"{name}.uff"
        paths[name].write_text(text)
    paths["empty_dir"] = folder / "empty_dir"
    paths["empty_dir"].mkdir()
    paths["not_h5"] = folder / "not.h5"
    paths["not_h5"].write_text("not an HDF5 file")
    frf, modal, sweep, zerodyn = paths["frf"], paths["modal"], paths["sweep"], paths["zerodyn"]
    bad_h5 = {
        "frf_nan_H": (frf, _set("frf/H", np.where(np.arange(3)[None, :, None] == 1, np.nan, 1e-4)
                                * np.ones((cf.FREQ.size, 3, 1)))),
        "frf_unsorted": (frf, _set("frf/freq", cf.FREQ[::-1].copy())),
        "frf_coherence": (frf, _set("frf/coherence", np.full((cf.FREQ.size, 3, 1), 7.5))),
        "frf_decay_text": (frf, _attr("frf", "window_decay", "abc")),
        "frf_decay_negative": (frf, _attr("frf", "window_decay", -1.0)),
        "frf_dofs_zero": (frf, _set("frf/out_dofs", np.array([0, 1, 2]))),
        "frf_schema": (frf, lambda h5: h5.attrs.__setitem__("schema", "other/9")),
        "frf_missing_H": (frf, lambda h5: h5.__delitem__("frf/H")),
        "frf_wrong_shape": (frf, _set("frf/H", np.ones((cf.FREQ.size, 3), complex))),
        "modal_nan_pole": (modal, _set("modal/poles", np.array([np.nan + 1j, -1 + 70j, -1 + 110j]))),
        "modal_dofs_repeat": (modal, _set("modal/dofs", np.array([1, 1, 2]))),
        "sweep_nan_H": (sweep, _set("sweep/H", np.full((cf.AMPLITUDES.size, cf.FREQ.size, 3, 3), np.nan + 0j))),
        "sweep_nl_dof_absent": (sweep, _attr("sweep", "nl_dof", 7)),
        "sweep_gap_text": (sweep, _attr("sweep", "gap", "wide")),
        "zerodyn_stable_text": (zerodyn, _attr("zerodyn", "stable", "no")),
    }
    for name, (src, edit) in bad_h5.items():
        paths[name] = _edit_h5(src, folder / f"{name}.h5", edit)
    for name, text in {"toml_bad": "[rig\nmasses = ", "toml_no_nl": "[rig]\nmasses = [1.0]\n",
                       "toml_nl_dof_text": RIG.read_text().replace("dof = 3 ", 'dof = "3" '),
                       "toml_nl_dof_float": RIG.read_text().replace("dof = 3 ", "dof = 3.5 "),
                       "toml_gap_text": RIG.read_text().replace("gap = 3.5e-5", 'gap = "3.5e-5"'),
                       "rig_nan_beta": RIG.read_text().replace("damping_beta = 2.0e-4", "damping_beta = nan"),
                       "rig_negative_mass": RIG.read_text().replace("masses = [1.4, 1.2, 0.9]", "masses = [1.4, -1.2, 0.9]"),
                       "rig_inf_spring": RIG.read_text().replace("grounding_springs = [2500.0", "grounding_springs = [inf"),
                       "matrix_bad": "[matrix]\nfn = [16.0]\nzeta = ['x']\n",
                       "matrix_missing_zeta": "[matrix]\nfn = [16.0]\n"}.items():
        paths[name] = folder / f"{name}.toml"
        paths[name].write_text(text)
    link = folder / "link.h5"
    link.symlink_to(paths["good_csv"])
    paths["link"] = link
    return paths


def _digest(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p)] = "link:" + os.readlink(p)
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = "dir"
    return out


# ---------------------------------------------------------------------------------------------
# the catalogue: (id, argv with {name} placeholders for inputs and {out} for the output, code, words)
# ---------------------------------------------------------------------------------------------
CASES: list[tuple[str, list[str], int, str]] = []


def case(cid, argv, code, words=""):
    CASES.append((cid, argv, code, words))


IMPORT = ["import", "{good_csv}", "-o", "{out}"]
for name in BAD_CSV:
    case(f"import-csv-{name}", ["import", "{%s}" % name, "-o", "{out}"], 1)
for name in ("uff_dx_zero", "uff_dx_negative", "uff_sigma_w_bad", "uff_sigma_w_text", "uff_sigma_w_negative",
             "uff_truncated", "uff_no_close", "uff_not_uff", "uff_nan_value", "uff_garbage_value", "uff_huge_value"):
    case(f"import-{name}", ["import", "{%s}" % name, "-o", "{out}"], 1)
for opt, value, code in [("--dofs", "x", 2), ("--dofs", "0", 2), ("--dofs", "1,1", 2), ("--dofs", "9", 1),
                         ("--dofs", "", 2), ("--dof-map", "1:3", 2), ("--dof-map", "a:3=1", 2),
                         ("--dof-map", "1:3=0", 2), ("--dof-map", "1:3=1,1:3=2", 2), ("--dof-map", "", 2),
                         ("--dof-map", "7:3=1", 1),
                         ("--window-decay", "-1", 2), ("--window-decay", "nan", 2), ("--window-decay", "abc", 2),
                         ("--window-decay", "inf", 2), ("--exp-window", "-1", 2), ("--exp-window", "nan", 2),
                         ("--force-window", "nan", 2), ("--force-window", "-2", 2), ("--units", "furlong", 2),
                         ("--force-sensitivity", "0", 2), ("--force-sensitivity", "nan", 2),
                         ("--flip-force-at", "x", 2)]:
    case(f"import-opt{opt}={value}", IMPORT + [opt, value], code)
case("import-missing-file", ["import", "{build}/nope.csv", "-o", "{out}"], 1, "no such file")
case("import-folder", ["import", "{empty_dir}", "-o", "{out}"], 2)
case("import-output-is-input", ["import", "{good_csv}", "-o", "{good_csv}"], 1, "names the input")
case("import-output-symlink", ["import", "{good_csv}", "-o", "{link}"], 1, "symbolic link")
case("import-output-device", ["import", "{good_csv}", "-o", "/dev/null"], 1, "not a regular file")
case("import-output-no-folder", ["import", "{good_csv}", "-o", "{build}/nope/frf.h5"], 1, "does not exist")
case("import-no-files", ["import", "-o", "{out}"], 2)

FIT = ["fit", "{frf}", "-o", "{out}"]
for name in ("frf_nan_H", "frf_unsorted", "frf_coherence", "frf_decay_text", "frf_decay_negative", "frf_dofs_zero",
             "frf_schema", "frf_missing_H", "frf_wrong_shape", "not_h5", "modal"):
    case(f"fit-{name}", ["fit", "{%s}" % name, "-o", "{out}"], 1)
for extra, code in [(["--band", "30", "3"], 2), (["--band", "nan", "5"], 2), (["--band", "-1", "5"], 2),
                    (["--band", "3"], 2), (["--band", "3:25"], 2), (["--modes", "0"], 2), (["--max-order", "0"], 2), (["--near", "abc"], 2),
                    (["--near", "-1"], 2), (["--tol-freq", "0"], 2), (["--tol-freq", "nan"], 2),
                    (["--max-error", "-1"], 2), (["--min-stable", "0"], 2), (["--band", "40", "50"], 1),
                    (["--tol-damping", "inf"], 2)]:
    case(f"fit-opt{' '.join(extra)}", FIT + extra, code)
case("fit-output-is-input", ["fit", "{frf}", "-o", "{frf}"], 1, "names the input")
case("fit-missing", ["fit", "{build}/nope.h5", "-o", "{out}"], 1)
case("fit-folder", ["fit", "{empty_dir}", "-o", "{out}"], 2)

SWEEP = ["sweep", "{modal}", "-o", "{out}", "--config", "{rig}"]
for name in ("modal_nan_pole", "modal_dofs_repeat", "not_h5", "frf"):
    case(f"sweep-{name}", ["sweep", "{%s}" % name, "-o", "{out}", "--config", "{rig}"], 1)
for extra, code in [(["--nl-dof", "0"], 2), (["--nl-dof", "x"], 2), (["--nl-dof", "4"], 1),
                    (["--gap", "0"], 2), (["--gap", "nan"], 2), (["--gap", "-1"], 2), (["--gap", "abc"], 2),
                    (["--k2", "-1"], 2), (["--k2", "inf"], 2), (["--eps", "1"], 2), (["--eps", "-0.1"], 2),
                    (["--eps", "nan"], 2), (["--amplitudes", "a,b"], 2), (["--amplitudes", "1:2"], 2),
                    (["--amplitudes", "1e-5:2e-5:0"], 2), (["--amplitudes", "1e-5:2e-5:x"], 2),
                    (["--amplitudes", "2e-5:1e-5:5"], 2), (["--amplitudes", "nan"], 2),
                    (["--amplitudes", "-1e-5"], 2), (["--amplitudes", ""], 2), (["--amplitudes", "1e-5,,2e-5"], 2),
                    (["--freq", "5"], 2), (["--freq", "20:5:10"], 2), (["--freq", "0:10:1"], 2),
                    (["--freq", "-1:10:5"], 2), (["--freq", "nan:1:3"], 2), (["--freq", "1:2:3:4"], 2),
                    (["--freq", "1:30:100000000"], 2), (["--amplitudes", "1e-5:1e-3:100000000"], 2),
                    (["--freq", "1:30:1000000", "--amplitudes", "1e-5:1e-3:1000"], 1),
                    (["--stepped-sine-amplitudes", "x"], 2)]:
    case(f"sweep-opt{' '.join(extra)}", SWEEP + extra, code)
for name in ("toml_bad", "toml_no_nl", "toml_nl_dof_text", "toml_nl_dof_float", "toml_gap_text"):
    case(f"sweep-config-{name}", ["sweep", "{modal}", "-o", "{out}", "--config", "{%s}" % name], 1)
case("sweep-config-missing", ["sweep", "{modal}", "-o", "{out}", "--config", "{build}/nope.toml"], 1)
case("sweep-output-is-input", ["sweep", "{modal}", "-o", "{modal}", "--config", "{rig}"], 1, "names the input")
case("sweep-output-is-config", ["sweep", "{modal}", "-o", "{rig}", "--config", "{rig}"], 1, "names the input")

ZERODYN = ["zerodyn", "{sweep}", "-o", "{out}"]
for name in ("sweep_nan_H", "sweep_nl_dof_absent", "sweep_gap_text", "modal", "not_h5"):
    case(f"zerodyn-{name}", ["zerodyn", "{%s}" % name, "-o", "{out}"], 1)
for extra, code in [(["--actuated-dofs", "0"], 2), (["--actuated-dofs", "x"], 2), (["--actuated-dofs", "1,1"], 2),
                    (["--actuated-dofs", "4"], 1), (["--actuated-dofs", "1,2,3"], 1), (["--actuated-dofs", ""], 2),
                    (["--actuated-dofs", "1.5"], 2), (["--band", "20", "8"], 2), (["--band", "x", "8"], 2),
                    (["--band", "8"], 2), (["--band", "nan", "20"], 2), (["--band", "8:20"], 2),
                    (["--band", "40", "50", "--method", "rfp"], 1),
                    (["--rfp-modes", "0"], 2), (["--rfp-modes", "x"], 2), (["--rfp-modes", "100"], 1),
                    (["--method", "magic"], 2)]:
    case(f"zerodyn-opt{' '.join(extra)}", ZERODYN + extra, code)
case("zerodyn-output-is-input", ["zerodyn", "{sweep}", "-o", "{sweep}"], 1, "names the input")

SIM = ["simulate", "{rig}", "--controller", "{modal}", "-o", "{out}"]
ONE = ["--fn", "16", "--zeta", "0.1"]
for extra, code in [(["--fn", "0", "--zeta", "0.1"], 2), (["--fn", "nan", "--zeta", "0.1"], 2),
                    (["--fn", "-1", "--zeta", "0.1"], 2), (["--fn", "abc", "--zeta", "0.1"], 2),
                    (["--fn", "16", "--zeta", "-0.1"], 2), (["--fn", "16", "--zeta", "nan"], 2),
                    (["--fn", "16"], 2), ([], 2), (ONE + ["--matrix", str(MATRIX)], 2),
                    (ONE + ["--rate", "0"], 2), (ONE + ["--rate", "30"], 1), (ONE + ["--rate", "1e9"], 1),
                    (ONE + ["--delay", "-1"], 2), (ONE + ["--delay", "1000000"], 1), (ONE + ["--force-limit", "-2"], 2),
                    (ONE + ["--force-limit", "nan"], 2), (ONE + ["--workers", "0"], 2), (ONE + ["--filter-order", "0"], 2),
                    (ONE + ["--filter-cutoff", "0"], 2), (ONE + ["--rate", "1e4", "--continuous"], 2),
                    (ONE + ["--actuated-dofs", "0"], 2), (ONE + ["--actuated-dofs", "4"], 1),
                    (ONE + ["--actuated-dofs", "2", "--zerodyn", "{zerodyn}"], 1),
                    (ONE + ["--zerodyn", "{zerodyn_stable_text}"], 1), (ONE + ["--zerodyn", "{sweep}"], 1),
                    (ONE + ["--zerodyn", "{build}/nope.h5"], 1)]:
    case(f"simulate-opt{' '.join(extra)}", SIM + extra, code)
for name in ("matrix_bad", "matrix_missing_zeta"):
    case(f"simulate-{name}", SIM + ["--matrix", "{%s}" % name], 1)
case("simulate-matrix-missing", SIM + ["--matrix", "{build}/nope.toml"], 1)
case("simulate-rig-bad", ["simulate", "{toml_bad}", "--controller", "{modal}", "-o", "{out}"] + ONE, 1)
case("simulate-rig-missing", ["simulate", "{build}/nope.toml", "--controller", "{modal}", "-o", "{out}"] + ONE, 1)
case("simulate-controller-frf", ["simulate", "{rig}", "--controller", "{frf}", "-o", "{out}"] + ONE, 1)
case("simulate-controller-nan", ["simulate", "{rig}", "--controller", "{modal_nan_pole}", "-o", "{out}"] + ONE, 1)
case("simulate-output-is-input", ["simulate", "{rig}", "--controller", "{modal}", "-o", "{modal}"] + ONE, 1,
     "names the input")

for name in ("rig_nan_beta", "rig_negative_mass", "rig_inf_spring", "toml_nl_dof_text", "toml_gap_text"):
    case(f"simulate-{name}", ["simulate", "{%s}" % name, "--controller", "{modal}", "-o", "{out}"] + ONE, 1)
    case(f"synth-{name}", ["synth", "{%s}" % name, "-o", "{out}"], 1)

EXPORT = ["export", "{modal}", "-o", "{out}"]
case("export-output-holding-input", ["export", "{modal}", "-o", "{build}"] + ONE, 1, "holds the input")
case("export-output-parent-of-input", ["export", "{modal}", "-o", "{build}/../empty_dir/.."] + ONE, 1, "holds the input")
case("export-output-file", ["export", "{modal}", "-o", "{good_csv}"] + ONE, 2)
for extra, code in [(["--fn", "nan", "--zeta", "0.1"], 2), (["--fn", "16", "--zeta", "-1"], 2), (["--fn", "16"], 2),
                    (ONE + ["--actuated-dofs", "5"], 1), (ONE + ["--actuated-dofs", "x"], 2), (ONE + ["--rate", "0"], 2)]:
    case(f"export-opt{' '.join(extra)}", EXPORT + extra, code)
case("export-controller-nan", ["export", "{modal_nan_pole}", "-o", "{out}"] + ONE, 1)

case("report-output-study-folder", ["report", "{build}", "-o", "{build}"], 1)
case("report-output-holds-study", ["report", "{build}", "-o", "{build}/.."], 1)
case("report-output-file", ["report", "{build}", "-o", "{good_csv}"], 2)
case("report-missing-folder", ["report", "{build}/nope", "-o", "{out}"], 1)
case("report-empty-folder", ["report", "{empty_dir}", "-o", "{out}"], 1)

case("synth-rig-missing", ["synth", "{build}/nope.toml", "-o", "{out}"], 1)
case("synth-rig-bad", ["synth", "{toml_bad}", "-o", "{out}"], 1)
case("synth-output-file", ["synth", "{rig}", "-o", "{good_csv}"], 2)
case("synth-output-foreign-folder", ["synth", "{rig}", "-o", "{build}"], 1, "neither empty")
case("synth-hits-0", ["synth", "{rig}", "-o", "{out}", "--hits", "0"], 2)
case("synth-noise-negative", ["synth", "{rig}", "-o", "{out}", "--noise", "-1"], 2)
case("synth-noise-nan", ["synth", "{rig}", "-o", "{out}", "--noise", "nan"], 2)
case("synth-seed-negative", ["synth", "{rig}", "-o", "{out}", "--seed", "-1"], 2)
IDENTIFY = ["identify", "{modal}", "{good_csv}", "-o", "{out}"]
for extra in (["--nl-dof", "0"], ["--nl-dof", "x"], ["--nl-dof", "3", "--confidence", "nan"],
              ["--nl-dof", "3", "--confidence", "0.1"], ["--nl-dof", "3", "--seed", "-1"], ["--nl-dof", "3", "--law", "magic"],
              ["--nl-dof", "3", "--harmonics", "-1"], []):
    case(f"identify-opt{' '.join(extra)}", IDENTIFY + extra, 2)

case("inspect-missing", ["inspect", "{build}/nope.h5"], 1)
case("inspect-not-h5", ["inspect", "{not_h5}"], 1)
case("inspect-schema", ["inspect", "{frf_schema}"], 1)
case("inspect-folder", ["inspect", "{empty_dir}"], 2)

case("unknown-command", ["frobnicate"], 2)
case("unknown-option", ["fit", "{frf}", "-o", "{out}", "--frobnicate"], 2)


def test_catalogue_is_large_enough():
    assert len(CASES) >= 150, len(CASES)
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("cid, argv, code, words", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_refused_cleanly(files, tmp_path, cid, argv, code, words):
    out = tmp_path / "out.h5"
    if cid.startswith(("report", "synth", "export")):
        out = tmp_path / "outdir"
    names = {k: str(v) for k, v in files.items()}
    args = [a.format(out=out, **names) for a in argv]
    before = _digest(files["build"].parent)
    result = CliRunner().invoke(main, args)
    assert result.exit_code == code, (args, result.output)
    lines = result.stderr.strip().splitlines()
    if code == 1:     # progress lines may come first; one error line, last, and nothing raw
        assert [l for l in lines if l.startswith("error")] == lines[-1:], lines
        assert "internal error" not in lines[-1], lines
        assert not any("Traceback" in l or "Warning:" in l for l in lines), lines
    else:
        assert lines and lines[-1].startswith("Error:"), lines
    assert words in result.stderr, result.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []                        # no litter
    assert _digest(files["build"].parent) == before              # inputs untouched
    assert not [p for p in files["build"].parent.rglob(".*.tmp")]
