"""The H1 estimate from spectra of several hits: the one implementation behind the import of
time records (:func:`recepfl.io.h1_estimate`) and the virtual hammer tests of the closed loop
(:func:`recepfl.closedloop.h1_estimate`), which differ only in windowing and axis layout.
"""

from __future__ import annotations

import numpy as np


def h1_from_spectra(F, X):
    """H1 and coherence from the spectra of h hits.

    H1_j(ω) = Σ_h F_h* X_hj / Σ_h |F_h|²,   γ²_j(ω) = |Σ_h F_h* X_hj|² / (Σ_h |F_h|² Σ_h |X_hj|²)

    Parameters
    ----------
    F : (h, L) complex
        Force spectra of the hits.
    X : (h, L, c) complex
        Response spectra of the c channels.

    Returns
    -------
    H1 : (L, c) complex
        Response per force (NaN where no force reached a line).
    coherence : (L, c) real
        NaN where a line has no force or no response.
    Gff : (L,) real
        Σ_h |F_h|².

    Examples
    --------
    >>> import numpy as np
    >>> F = np.array([[1.0 + 0j, 2.0], [2.0, 1.0j]])
    >>> H1, coherence, Gff = h1_from_spectra(F, 3 * F[:, :, None])    # a noise-free gain of 3
    >>> H1[:, 0].real, coherence[:, 0], Gff
    (array([3., 3.]), array([1., 1.]), array([5., 5.]))
    """
    F = np.asarray(F)
    X = np.asarray(X)
    Gfx = np.einsum("hl,hlc->lc", F.conj(), X)
    Gff = np.sum(np.abs(F) ** 2, axis=0)
    Gxx = np.sum(np.abs(X) ** 2, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        H1 = Gfx / Gff[:, None]
        coherence = np.abs(Gfx) ** 2 / (Gff[:, None] * Gxx)
    return H1, coherence, Gff
