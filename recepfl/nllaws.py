"""Force laws of the identification (``recepfl identify --law``): describing functions N(X; p) with
their derivatives and time-domain forces, for the fit of :mod:`recepfl.nlident`.

* ``gap``: the gap spring with friction, eqs (5)–(10) with the dissipative friction sign
  (docs/nonlinear.md): N = k2[1 − α(g/X)] + i(2εk2/π)(1 − g/X)² for X > g, 0 below;
* ``deadzone``: the same with ε = 0 (eqs 5–6);
* ``cubic``: a hardening cubic spring f = k3 x³, N = (3/4) k3 X²;
* ``friction``: Coulomb friction f = μ sign ẋ, N = 4iμ/(πX).

The gap laws evaluate :class:`recepfl.nonlinear.GapStiffness` and :class:`~recepfl.nonlinear.GapFriction`
(one implementation of eqs 5–10); ∂N/∂g uses dα/dχ = (4/π)√(1 − χ²).
"""

from __future__ import annotations

import numpy as np

from .nonlinear import GapFriction, GapStiffness, alpha

__all__ = ["Law", "GapLaw", "DeadZoneLaw", "CubicLaw", "FrictionLaw", "LAWS"]


def _chi(X, gap):
    return np.clip(gap / np.asarray(X, dtype=float), 0.0, 1.0)


class Law:
    """A force law's describing function N(X; p) with its derivatives, for the fit."""

    name = ""
    params: tuple[str, ...] = ()
    units: tuple[str, ...] = ()

    def __call__(self, X, p):
        raise NotImplementedError

    def jacobian(self, X, p):
        """(A, P) complex, ∂N/∂p."""
        raise NotImplementedError

    def force(self, x, v, p):
        """The force law f(x, ẋ) in time, N."""
        raise NotImplementedError

    def guess(self, X, N, w):
        """A starting point from the points (grid search or closed form)."""
        raise NotImplementedError

    bounds = ((), ())


class GapLaw(Law):
    """The gap spring with friction, eqs (5)–(10): N = k2[1 − α(g/X)] + i(2εk2/π)(1 − g/X)² for X > g."""

    name = "gap"
    params = ("gap", "k2", "eps")
    units = ("m", "N/m", "")
    friction = True

    def __call__(self, X, p):
        g, k2 = p[0], p[1]
        eps = p[2] if self.friction else 0.0
        return (GapStiffness(g, k2).describing_function(X)
                + 1j * GapFriction(g, k2, eps).hysteretic_stiffness(X))

    def force(self, x, v, p):
        eps = p[2] if self.friction else 0.0
        return GapStiffness(p[0], p[1])(x) + GapFriction(p[0], p[1], eps)(x, v)

    def jacobian(self, X, p):
        X = np.asarray(X, dtype=float)
        g, k2 = p[0], p[1]
        eps = p[2] if self.friction else 0.0
        chi = _chi(X, g)
        above = X > g
        root = np.sqrt(1 - chi**2)
        d_g = np.where(above, -k2 * (4 / np.pi) * root / X - 1j * (4 * eps * k2 / np.pi) * (1 - chi) / X, 0.0)
        d_k2 = np.where(above, (1 - alpha(chi)) + 1j * (2 * eps / np.pi) * (1 - chi) ** 2, 0.0)
        columns = [d_g, d_k2]
        if self.friction:
            columns.append(np.where(above, 1j * (2 * k2 / np.pi) * (1 - chi) ** 2, 0.0))
        return np.stack(columns, axis=-1).astype(complex)

    def guess(self, X, N, w):
        """Grid over the gap; for each g, k2 and εk2 by weighted linear least squares."""
        X = np.asarray(X, float)
        lo = max(np.min(X) * 0.5, np.max(X) * 1e-3)
        best = None
        for g in np.geomspace(lo, np.max(X), 300)[:-1]:
            chi = _chi(X, g)
            a = np.where(X > g, 1 - alpha(chi), 0.0)
            b = np.where(X > g, (2 / np.pi) * (1 - chi) ** 2, 0.0)
            wa, wb = np.sum(w**2 * a * a), np.sum(w**2 * b * b)
            if wa <= 0 or wb <= 0:
                continue
            k2 = np.sum(w**2 * a * N.real) / wa
            c = np.sum(w**2 * b * N.imag) / wb if self.friction else 0.0
            cost = np.sum(w**2 * ((N.real - k2 * a) ** 2 + (N.imag - c * b) ** 2))
            if k2 > 0 and (best is None or cost < best[0]):
                best = (cost, g, k2, c / k2)
        if best is None:
            return None
        return np.array(best[1:4] if self.friction else best[1:3])

    @property
    def bounds(self):
        if self.friction:
            return (np.array([0.0, 0.0, -1.0]), np.array([np.inf, np.inf, 1.0]))
        return (np.array([0.0, 0.0]), np.array([np.inf, np.inf]))


class DeadZoneLaw(GapLaw):
    """The gap spring without friction (eqs 5–6): N = k2[1 − α(g/X)]."""

    name = "deadzone"
    params = ("gap", "k2")
    units = ("m", "N/m")
    friction = False


class CubicLaw(Law):
    """Hardening cubic spring f = k3 x³: N = (3/4) k3 X²."""

    name = "cubic"
    params = ("k3",)
    units = ("N/m^3",)
    bounds = (np.array([-np.inf]), np.array([np.inf]))

    def __call__(self, X, p):
        return 0.75 * p[0] * np.asarray(X, float) ** 2 + 0j

    def jacobian(self, X, p):
        return (0.75 * np.asarray(X, float) ** 2)[:, None] + 0j

    def force(self, x, v, p):
        return p[0] * x**3

    def guess(self, X, N, w):
        a = 0.75 * X**2
        return np.array([np.sum(w**2 * a * N.real) / np.sum(w**2 * a * a)])


class FrictionLaw(Law):
    """Coulomb friction f = μ sign(ẋ): N = 4iμ/(πX) (dissipative for μ > 0)."""

    name = "friction"
    params = ("mu",)
    units = ("N",)
    bounds = (np.array([-np.inf]), np.array([np.inf]))

    def __call__(self, X, p):
        return 4j * p[0] / (np.pi * np.asarray(X, float))

    def jacobian(self, X, p):
        return (4j / (np.pi * np.asarray(X, float)))[:, None]

    def force(self, x, v, p):
        return p[0] * np.sign(v)

    def guess(self, X, N, w):
        b = 4 / (np.pi * X)
        return np.array([np.sum(w**2 * b * N.imag) / np.sum(w**2 * b * b)])


LAWS: dict[str, Law] = {law.name: law for law in (GapLaw(), DeadZoneLaw(), CubicLaw(), FrictionLaw())}
