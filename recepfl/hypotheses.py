"""The loop as built as a study of hypotheses: a simulated matrix scored against the paper's Figure 13.

The paper does not publish its loop in enough detail to rebuild it (filter placement, actuator
dynamics, the saturator's limit relative to the hits). Each configuration tried is a
*hypothesis*; a simulated 3 × 13 matrix (sim.h5 summary) is scored here against the paper's
observations of section 6 (Fig. 13), one by one, each with a stated threshold. A hypothesis is
"consistent" when every observation is, and "ruled out" by the observations it fails — never
"reproduced": agreement with a handful of qualitative statements does not show that the loop
was the paper's.

The observations (section 6 of the paper, the text beside Figure 13):

O1  13.5 Hz: the identified f_n is very close to the assigned one in every test (|Δf_n| ≤ 3 %).
O2  13.5 Hz: ζ is assigned accurately up to ζ = 25 % (|Δζ/ζ| ≤ 10 %), short beyond.
O3  16 Hz: the lowest workable ζ is 3.5 % (2.5 % saturates, 3.5 % and above do not).
O4  16 Hz: f_n well aligned (|Δf_n| ≤ 3 %), ζ slightly short (median Δζ/ζ in −25 % … 0).
O5  19 Hz: the lowest workable ζ is 7.5 % (2.5–5 % saturate, 7.5 % and above do not).
O6  19 Hz: f_n very well assigned (|Δf_n| ≤ 3 %); ζ rises with the assignment but falls short
    of it (median Δζ/ζ < −10 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: thresholds of the scoring (module docstring)
FN_TOLERANCE = 0.03
ZETA_ACCURATE = 0.10
ZETA_SLIGHTLY_SHORT = (-0.25, 0.0)
ZETA_SHORT = -0.10


@dataclass(frozen=True)
class Score:
    """One observation scored on one simulated matrix."""

    key: str
    observation: str
    consistent: bool | None      # None: cannot be judged (no case identified)
    evidence: str


def _rows(summary, fn):
    sel = np.isclose(np.asarray(summary["fn_assigned"], float), fn)
    out = {k: np.asarray(v)[sel] for k, v in summary.items() if np.ndim(v) == 1 and len(v) == sel.size}
    order = np.argsort(out["zeta_assigned"])
    return {k: v[order] for k, v in out.items()}


def _failed(r):
    """Cases that cannot be performed: saturated, diverged or predicted unstable."""
    bad = np.asarray(r["saturated"], bool) | np.asarray(r["diverged"], bool)
    if "stable_predicted" in r:
        bad |= ~np.asarray(r["stable_predicted"], bool)
    return bad


def _pct(x) -> str:
    return f"{100 * x:+.3g} %"


def _zlist(z) -> str:
    return ", ".join(f"{100 * v:g}" for v in z) + " %" if len(z) else "none"


def _lowest_workable(r, expected: float, key: str, text: str) -> Score:
    bad = _failed(r)
    z = r["zeta_assigned"]
    ok = z[~bad]
    lowest = float(ok.min()) if ok.size else np.nan
    consistent = bool(np.isclose(lowest, expected) and np.all(bad[z < expected]) and not np.any(bad[z >= expected]))
    return Score(key, text, consistent, f"saturated or unstable at ζ = {_zlist(z[bad])}; lowest workable "
                 f"{'none' if not ok.size else f'{100 * lowest:g} %'} (paper {100 * expected:g} %)")


def _errors(r):
    ok = ~_failed(r) & np.isfinite(r["fn_identified"]) & np.isfinite(r["zeta_identified"])
    dfn = r["fn_identified"] / r["fn_assigned"] - 1
    dz = r["zeta_identified"] / r["zeta_assigned"] - 1
    return ok, dfn, dz


def _aligned_short(r, key: str, text: str, zeta_ok, threshold: str) -> Score:
    """f_n within :data:`FN_TOLERANCE` in every identified case and ``zeta_ok(median Δζ/ζ, rising)``."""
    ok, dfn, dz = _errors(r)
    if not ok.any():
        return Score(key, text, None, "no case identified")
    worst = float(np.max(np.abs(dfn[ok])))
    med = float(np.median(dz[ok]))
    rising = bool(np.all(np.diff(r["zeta_identified"][ok]) > 0))
    return Score(key, text, bool(worst <= FN_TOLERANCE and zeta_ok(med, rising)),
                 f"worst |Δf_n| {100 * worst:.3g} %, median Δζ/ζ {_pct(med)} {threshold}, "
                 f"ζ {'rises' if rising else 'does not rise'} with the assignment")


def score(summary) -> list[Score]:
    """Score a sim.h5 summary (dict of (C,) columns) against observations O1–O6."""
    out = []
    r = _rows(summary, 13.5)
    ok, dfn, dz = _errors(r)
    worst = np.max(np.abs(dfn[ok])) if ok.any() else np.nan
    out.append(Score("O1", "13.5 Hz: f_n very close to the assignment in every test",
                     None if not ok.any() else bool(worst <= FN_TOLERANCE),
                     f"worst |Δf_n| {100 * worst:.3g} % (threshold {100 * FN_TOLERANCE:g} %)"))
    low = ok & (r["zeta_assigned"] <= 0.25 + 1e-9)
    high = ok & (r["zeta_assigned"] > 0.25 + 1e-9)
    worst_low = np.max(np.abs(dz[low])) if low.any() else np.nan
    short_high = bool(np.all(dz[high] < 0)) if high.any() else True
    out.append(Score("O2", "13.5 Hz: ζ accurate up to 25 %, short beyond",
                     None if not low.any() else bool(worst_low <= ZETA_ACCURATE and short_high),
                     f"worst |Δζ/ζ| up to 25 %: {100 * worst_low:.3g} % (threshold {100 * ZETA_ACCURATE:g} %); "
                     f"beyond: {'short' if short_high else 'not short'} ({_pct(np.median(dz[high])) if high.any() else '–'} median)"))
    r = _rows(summary, 16.0)
    out.append(_lowest_workable(r, 0.035, "O3", "16 Hz: lowest workable ζ 3.5 %"))
    out.append(_aligned_short(r, "O4", "16 Hz: f_n well aligned, ζ slightly short",
                              lambda med, rising: ZETA_SLIGHTLY_SHORT[0] <= med <= ZETA_SLIGHTLY_SHORT[1],
                              "(−25 … 0 %)"))
    r = _rows(summary, 19.0)
    out.append(_lowest_workable(r, 0.075, "O5", "19 Hz: lowest workable ζ 7.5 %"))
    out.append(_aligned_short(r, "O6", "19 Hz: f_n very well assigned; ζ rising but short",
                              lambda med, rising: med < ZETA_SHORT and rising,
                              f"(threshold {100 * ZETA_SHORT:g} %)"))
    return out


def verdict(scores: list[Score]) -> str:
    """"consistent" or "ruled out by O…" (never "reproduced")."""
    failed = [s.key for s in scores if s.consistent is False]
    unknown = [s.key for s in scores if s.consistent is None]
    if failed:
        return "ruled out by " + ", ".join(failed) + (f" (not judged: {', '.join(unknown)})" if unknown else "")
    if unknown:
        return "consistent where it can be judged (not judged: " + ", ".join(unknown) + ")"
    return "consistent"


def summary_of(stored) -> dict:
    """The (C,) summary columns of a read sim.h5."""
    keys = [k for k in stored.keys() if k.startswith("sim/summary/")]
    return {k.rsplit("/", 1)[1]: np.asarray(stored[k]) for k in keys}


def main(argv=None) -> int:
    """``python -m recepfl.hypotheses SIM.h5 ...``: the scores of each file, one line per observation."""
    import sys

    from . import store

    for path in (argv if argv is not None else sys.argv[1:]):
        stored = store.read(path, "sim")
        scores = score(summary_of(stored))
        print(f"{path}: {verdict(scores)}")
        for s in scores:
            mark = {True: "consistent", False: "ruled out", None: "not judged"}[s.consistent]
            print(f"  {s.key} {mark:10s} {s.observation}: {s.evidence}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
