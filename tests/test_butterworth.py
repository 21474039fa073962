"""recepfl.control.butterworth against scipy.signal (butter's second-order sections, tf2ss, and
the frequency response of the cascade by freqz)."""

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from recepfl.control.butterworth import lowpass_sections, section_state_space


@settings(max_examples=200, deadline=None)
@given(order=st.integers(1, 8), rate=st.sampled_from([64.5, 128.0, 1000.0, 10000.0]),
       fraction=st.floats(0.002, 0.49))
def test_sections_are_scipy_butter(order, rate, fraction):
    cutoff = fraction * rate
    ref = scipy.signal.butter(order, cutoff, btype="low", output="sos", fs=rate)
    got = lowpass_sections(order, cutoff, rate)
    assert got.shape == ref.shape
    # each coefficient to its own size (b of the first section is ~1e-12 at the lowest cut-offs),
    # the exact zeros of a first-order section's b2, a2 exactly
    assert np.all(np.abs(got - ref) <= 1e-13 * np.abs(ref)), np.abs(got - ref) / np.abs(ref)


@pytest.mark.parametrize("order", range(1, 9))
def test_cascade_response_is_freqz(order):
    rate, cutoff = 128.0, 21.0
    sos = lowpass_sections(order, cutoff, rate)
    f = np.array([0.0, 1.0, 10.0, 21.0, 40.0, 63.0])
    _, ref = scipy.signal.sosfreqz(scipy.signal.butter(order, cutoff, output="sos", fs=rate), worN=f, fs=rate)
    z = np.exp(2j * np.pi * f / rate)
    got = np.ones_like(z)
    for section in sos:
        A, B, C, D = section_state_space(section)
        got *= np.array([(C @ np.linalg.solve(zk * np.eye(2) - A, B) + D)[0, 0] for zk in z])
    np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-14)
    assert abs(got[0] - 1) < 1e-12          # unit gain at DC


def test_section_state_space_is_tf2ss():
    for section in lowpass_sections(5, 30.0, 128.0):
        for ours, theirs in zip(section_state_space(section), scipy.signal.tf2ss(section[:3], section[3:])):
            np.testing.assert_allclose(ours, theirs, rtol=1e-14, atol=1e-16)


