"""Property-based fuzz of ``recepfl import`` (tests/fuzz_import.py): a mutated CSV or UFF58 file is
either refused with a RecepflError or gives a frf.h5 whose every dataset is finite and consistent.

Bounded to a few seconds in ``make test``; the slow variant runs many more examples
(``make test-slow``), and ``tests/fuzz_import.py --files 25000`` is the long run.
"""

import tempfile
from pathlib import Path

import pytest

from hypothesis import HealthCheck, given, settings, strategies as st

import fuzz_import

SEED_TEXT = {name: (make(), suffix) for name, (make, suffix) in fuzz_import.SEEDS.items()}
OP = st.tuples(st.sampled_from(fuzz_import.OPS), st.integers(0, 9999), st.integers(0, 9999), st.integers(0, 9999))


def _check(seed, ops):
    text, suffix = SEED_TEXT[seed]
    with tempfile.TemporaryDirectory() as tmp:
        outcome, detail = fuzz_import.check_one(fuzz_import.mutate(text, ops), suffix, Path(tmp))
    assert outcome in ("refused", "accepted"), (seed, ops, outcome, detail)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.sampled_from(sorted(SEED_TEXT)), ops=st.lists(OP, min_size=1, max_size=4))
def test_fuzzed_import_is_refused_or_sound(seed, ops):
    _check(seed, ops)


@pytest.mark.slow
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.sampled_from(sorted(SEED_TEXT)), ops=st.lists(OP, min_size=1, max_size=6))
def test_fuzzed_import_is_refused_or_sound_long(seed, ops):
    _check(seed, ops)


def test_the_seeds_themselves_are_accepted():
    """The fuzz would prove nothing if its seeds were refused."""
    for seed, (text, suffix) in SEED_TEXT.items():
        with tempfile.TemporaryDirectory() as tmp:
            outcome, detail = fuzz_import.check_one(text.encode(), suffix, Path(tmp))
        assert outcome == "accepted", (seed, detail)
