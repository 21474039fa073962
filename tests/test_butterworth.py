"""recepfl.control.butterworth against scipy.signal (butter's second-order sections, tf2ss, and
the frequency response of the cascade by freqz)."""

import numpy as np
import pytest
import scipy.signal
from hypothesis import example, given, settings
from hypothesis import strategies as st

from recepfl.control.butterworth import lowpass_sections, section_state_space


@settings(max_examples=200, deadline=None)
@example(order=1, rate=64.5, fraction=0.25)    # a1 zero in exact arithmetic (found by hypothesis)
@example(order=4, rate=1000.0, fraction=0.25)
@given(order=st.integers(1, 8), rate=st.sampled_from([64.5, 128.0, 1000.0, 10000.0]),
       fraction=st.floats(0.002, 0.49))
def test_sections_are_scipy_butter(order, rate, fraction):
    cutoff = fraction * rate
    ref = scipy.signal.butter(order, cutoff, btype="low", output="sos", fs=rate)
    got = lowpass_sections(order, cutoff, rate)
    assert got.shape == ref.shape
    # each coefficient to its own size (b of the first section is ~1e-12 at the lowest cut-offs),
    # with a floor at rounding of the largest coefficient of its b or a: a coefficient that is
    # zero in exact arithmetic (a1 at a cut-off of a quarter of the rate, tan(π/4) = 1) is
    # ~1e-16 in either computation, with no relative agreement to ask of it
    b_scale = np.abs(ref[:, :3]).max(axis=1, keepdims=True)
    a_scale = np.abs(ref[:, 3:]).max(axis=1, keepdims=True)
    floor = 1e-15 * np.hstack([np.repeat(b_scale, 3, axis=1), np.repeat(a_scale, 3, axis=1)])
    err = np.abs(got - ref)
    assert np.all(err <= 1e-13 * np.abs(ref) + floor), err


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


