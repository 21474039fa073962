"""Fuzzing ``recepfl import``: mutated CSV and UFF58 files must be refused cleanly or give a sound frf.h5.

A run mutates small valid seed files (an FRF CSV with coherence, an ascii UFF58 FRF set, ascii
UFF58 time records of a hammer hit) with line and field operations (nasty numbers, deleted,
duplicated, swapped or truncated lines, random bytes) and imports each one in-process. Every
outcome is one of:

* ``refused``: a :class:`recepfl.errors.RecepflError` (what the CLI prints as one ``error:`` line);
* ``accepted``: a frf.h5 was written; it is read back through :func:`recepfl.store.read` (the reader
  of ``fit``) and checked independently here: every dataset finite, the frequency axis strictly
  increasing, coherence in [0, 1], shapes consistent, σ_w finite and ≥ 0;
* ``bad_accepted``: accepted but failing that check — a defect;
* ``internal``: any other exception — a defect.

Used by ``tests/test_fuzz_import.py`` (hypothesis, bounded) and as a script for long runs::

    .venv/bin/python tests/fuzz_import.py --files 25000 --seed 1
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

NASTY = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-308", "0", "-0", "0.0", "abc", "", "1,5", "0x10",
         "1e999", "--1", "+", ".", "1e", "9" * 400, "1e305", "-1", "7.5", "1.0e+30", "  ", "\t", "é", "1_000"]


def seed_csv() -> str:
    freq = np.linspace(1.0, 30.0, 24)
    omega = 2 * np.pi * freq
    lines = ["# recepfl-csv 1", "# quantity = receptance", "# window_decay = 0.05",
             "freq_hz,re(1:+3/1:+3),im(1:+3/1:+3),coh(1:+3/1:+3),re(2:+3/1:+3),im(2:+3/1:+3)"]
    for f, w in zip(freq, omega):
        h1 = 1.0 / (2500.0 - 1.4 * w * w + 0.7j * w)
        h2 = 0.5 / (2500.0 - 1.4 * w * w + 0.7j * w)
        lines.append(",".join(repr(float(v)) for v in (f, h1.real, h1.imag, 0.98, h2.real, h2.imag)))
    return "\n".join(lines) + "\n"


def _uff_text(datasets) -> str:
    from recepfl import uff

    with tempfile.TemporaryDirectory() as tmp:
        path = uff.write(Path(tmp) / "seed.uff", datasets)
        return path.read_text()


def seed_uff_frf() -> str:
    from recepfl import uff

    freq = np.linspace(0.0, 30.0, 16)
    omega = 2 * np.pi * freq
    H = 1.0 / (2500.0 - 1.4 * omega ** 2 + 0.7j * omega)
    return _uff_text([uff.dataset_58(func_type=uff.FUNC_FRF, data=H, abscissa_min=0.0, abscissa_inc=2.0,
                                     rsp_node=1, rsp_dir=3, ref_node=1, ref_dir=3, ordinate=uff.DISPLACEMENT,
                                     denominator=uff.FORCE, id2="sigma_w=0.05 1/s")])


def seed_uff_time() -> str:
    from recepfl import uff

    dt, n = 1 / 64, 64
    t = np.arange(n) * dt
    force = np.where(t < 0.05, np.sin(np.pi * t / 0.05), 0.0) * 10
    response = np.exp(-3 * t) * np.sin(2 * np.pi * 7 * t) * 1e-3
    return _uff_text([uff.dataset_58(func_type=uff.FUNC_TIME, data=force, abscissa_min=0.0, abscissa_inc=dt,
                                     rsp_node=1, rsp_dir=3, ordinate=uff.FORCE),
                      uff.dataset_58(func_type=uff.FUNC_TIME, data=response, abscissa_min=0.0, abscissa_inc=dt,
                                     rsp_node=1, rsp_dir=3, ordinate=uff.DISPLACEMENT)])


SEEDS = {"csv": (seed_csv, ".csv"), "uff_frf": (seed_uff_frf, ".uff"), "uff_time": (seed_uff_time, ".uff")}


def mutate(text: str, ops) -> bytes:
    """Apply ``ops`` — tuples (name, a, b, c) of small integers — to ``text`` (see the module doc)."""
    lines = text.split("\n")
    data = None
    for name, a, b, c in ops:
        if not lines:
            break
        i = a % len(lines)
        if name == "field":               # replace one whitespace/comma separated field by a nasty value
            fields = lines[i].replace(",", " ,").split(" ")
            slots = [k for k, f in enumerate(fields) if f.strip(",")]
            if slots:
                k = slots[b % len(slots)]
                comma = "," if fields[k].startswith(",") else ""
                value = NASTY[c % len(NASTY)]
                width = len(fields[k]) - len(comma)
                fields[k] = comma + (value.rjust(width) if len(value) < width else value)
                lines[i] = " ".join(fields).replace(" ,", ",")
        elif name == "scale":             # multiply one number by 10**k
            fields = lines[i].replace(",", " , ").split()
            nums = [k for k, f in enumerate(fields) if _is_number(f)]
            if nums:
                k = nums[b % len(nums)]
                fields[k] = repr(float(fields[k]) * 10.0 ** ((c % 600) - 300))
                lines[i] = " ".join(fields).replace(" , ", ",")
        elif name == "delete":
            del lines[i]
        elif name == "duplicate":
            lines.insert(i, lines[i])
        elif name == "swap":
            j = b % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
        elif name == "truncate":
            lines = lines[: i + 1]
            lines[-1] = lines[-1][: b % (len(lines[-1]) + 1)]
        elif name == "bytes":
            data = "\n".join(lines).encode()
            pos = (a * 7919 + b) % (len(data) + 1)
            noise = bytes((b * 31 + c * 17 + k * 13) % 256 for k in range(1 + c % 8))
            data = data[:pos] + noise + data[pos:]
            lines = data.decode("latin-1").split("\n")
    out = "\n".join(lines).encode("latin-1", errors="replace") if data is None else "\n".join(lines).encode("latin-1")
    return out


def _is_number(text: str) -> bool:
    try:
        return np.isfinite(float(text))
    except ValueError:
        return False


OPS = ("field", "field", "field", "scale", "scale", "delete", "duplicate", "swap", "truncate", "bytes")


def random_ops(rng: random.Random, count: int | None = None):
    count = rng.randint(1, 4) if count is None else count
    return [(rng.choice(OPS), rng.randrange(10_000), rng.randrange(10_000), rng.randrange(10_000))
            for _ in range(count)]


def sound_file(path: Path) -> str | None:
    """Why an accepted frf.h5 is unsound (None when it is sound): checked here, not by recepfl."""
    import h5py

    from recepfl import store

    store.read(path, "frf")                       # fit's reader must accept what import wrote
    with h5py.File(path, "r") as h5:
        freq, H = h5["frf/freq"][()], h5["frf/H"][()]
        out_dofs, in_dofs = h5["frf/out_dofs"][()], h5["frf/in_dofs"][()]
        coh = h5["frf/coherence"][()] if "frf/coherence" in h5 else None
        sigma = h5["frf"].attrs.get("window_decay")
    if H.shape != (freq.size, out_dofs.size, in_dofs.size):
        return f"shape {H.shape} against {freq.size} lines, {out_dofs.size}×{in_dofs.size} DOFs"
    if freq.size < 2 or not np.all(np.isfinite(freq)) or np.any(np.diff(freq) <= 0) or freq[0] < 0:
        return "frequency axis not finite, non-negative and strictly increasing"
    if not np.all(np.isfinite(H)):
        return "non-finite H"
    if np.any(np.abs(H) >= 1e100):
        return "|H| ≥ 1e100"
    if coh is not None and (coh.shape != H.shape or not np.all((coh >= 0) & (coh <= 1))):
        return "coherence outside [0, 1] or misshapen"
    if sigma is None or not np.isfinite(sigma) or sigma < 0:
        return f"window decay {sigma!r}"
    return None


def check_one(data: bytes, suffix: str, folder: Path) -> tuple[str, str]:
    """Import one mutated file in-process; returns (outcome, detail). See the module doc."""
    from recepfl import io, store
    from recepfl.errors import RecepflError

    src = folder / f"in{suffix}"
    src.write_bytes(data)
    out = folder / "frf.h5"
    if out.exists():
        out.unlink()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            matrix = io.import_files([src])
            store.write(out, "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), inputs=[src], command="fuzz")
    except RecepflError as exc:
        return "refused", str(exc).splitlines()[0][:200]
    except Exception as exc:  # noqa: BLE001 — the point of the fuzz
        return "internal", f"{type(exc).__name__}: {exc}"[:300] + "\n" + traceback.format_exc(limit=3)
    try:
        why = sound_file(out)
    except RecepflError as exc:
        return "bad_accepted", f"written but refused on reading: {exc}"
    return ("bad_accepted", why) if why else ("accepted", "")


def run(files: int, seed: int, report_every: int = 1000) -> dict:
    rng = random.Random(seed)
    seeds = {name: (make(), suffix) for name, (make, suffix) in SEEDS.items()}
    counts: dict[str, int] = {"refused": 0, "accepted": 0, "bad_accepted": 0, "internal": 0}
    by_seed = {name: dict.fromkeys(counts, 0) for name in seeds}
    examples: list[dict] = []
    start = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for k in range(files):
            name = list(seeds)[k % len(seeds)]
            text, suffix = seeds[name]
            ops = random_ops(rng)
            outcome, detail = check_one(mutate(text, ops), suffix, folder)
            counts[outcome] += 1
            by_seed[name][outcome] += 1
            if outcome in ("internal", "bad_accepted") and len(examples) < 20:
                examples.append({"seed": name, "ops": ops, "outcome": outcome, "detail": detail})
            if report_every and (k + 1) % report_every == 0:
                print(f"{k + 1} files, {time.time() - start:.0f} s: {counts}", file=sys.stderr, flush=True)
    return {"files": files, "seed": seed, "seconds": round(time.time() - start, 1), "counts": counts,
            "by_seed": by_seed, "examples": examples}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=25_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    result = run(args.files, args.seed)
    print(json.dumps(result, indent=1))
    bad = result["counts"]["internal"] + result["counts"]["bad_accepted"]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
