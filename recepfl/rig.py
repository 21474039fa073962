"""The gap rig as a lumped model: TOML in, M, C, K and the exact receptance out.

The papers publish no M, C, K; the reference rig of DESIGN.md ("The reference rig
(assumed)") is a chain of three masses with grounding springs, stiffness-proportional damping
and a gap spring with friction at DOF 3 (Figures 2 and 4, eqs 7–8). The controller never
sees these matrices: they make the virtual test data (``synth``) and the time-domain plant
(``simulate``), and they are the independent reference in the tests.

TOML layout (see ``pipelines/gap_rig.toml``)::

    [rig]
    masses = [1.4, 1.2, 0.9]              # kg
    grounding_springs = [2500, 3000, 2800] # N/m, DOF i to ground
    connecting_springs = [6000, 1500]      # N/m, between DOF i and i+1
    damping_beta = 2e-4                    # s, C = beta K
    # or explicit matrices: M = [[...]], K = [[...]], C = [[...]]

    [nonlinearity]
    dof = 3        # DOFs are numbered from 1
    gap = 3.5e-5   # m (or gap_left / gap_right)
    k2 = 1722.6    # N/m, setting-spring stiffness
    eps = 0.3954   # friction coefficient of eq (7)

Other tables (``[synth]``, ``[hammer]``, ``[sensors]``, ``[loop]``…) belong to the stages that
read them and are kept raw in :attr:`Rig.config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .nonlinear import gap_friction_force, gap_stiffness_force



@dataclass(frozen=True)
class GapNonlinearity:
    """Gap (clearance) spring with Coulomb friction at one DOF, eqs (7)–(8).

    The setting spring ``k2`` engages when x ≥ ``gap_right`` or x ≤ −``gap_left``; while engaged,
    a friction force ``eps`` |f_K| sign(ẋ) opposes the motion.
    """

    dof: int
    gap_left: float
    gap_right: float
    k2: float
    eps: float

    @property
    def gap(self) -> float:
        """The gap g of eqs (6), (10) (the describing functions assume g1 = g2)."""
        if not math.isclose(self.gap_left, self.gap_right, rel_tol=1e-12):
            raise ConfigError(
                f"the describing function needs a symmetric gap; gap_left = {self.gap_left}, "
                f"gap_right = {self.gap_right}"
            )
        return self.gap_left

    def stiffness_force(self, x):
        """f_K of eq (8): k2 (x − g2) for x ≥ g2, k2 (x + g1) for x ≤ −g1, else 0
        (:func:`recepfl.nonlinear.gap_stiffness_force`)."""
        return gap_stiffness_force(x, self.gap_left, self.gap_right, self.k2)

    def friction_force(self, x, v):
        """f_C of eq (7): eps |f_K| sign(ẋ) (:func:`recepfl.nonlinear.gap_friction_force`)."""
        return gap_friction_force(x, v, self.gap_left, self.gap_right, self.k2, self.eps)


@dataclass
class Rig:
    """Lumped model of the rig: mass, damping and stiffness matrices plus the gap nonlinearity."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    nonlinearity: GapNonlinearity | None = None
    name: str = "rig"
    config: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def n(self) -> int:
        return self.M.shape[0]

    @property
    def dofs(self) -> np.ndarray:
        """DOF numbers, from 1."""
        return np.arange(1, self.n + 1)

    def section(self, name: str) -> dict[str, Any]:
        """A raw TOML table of this rig file (empty when absent)."""
        return dict(self.config.get(name, {}))

    def receptance(self, freq) -> np.ndarray:
        """Exact receptance H(iω) = (K − ω²M + iωC)⁻¹ of the underlying linear rig.

        Parameters
        ----------
        freq : (F,) Hz

        Returns
        -------
        H : (F, n, n) complex, receptance in m/N
        """
        omega = 2 * np.pi * np.asarray(freq, dtype=float)
        return receptance_mck(self.M, self.C, self.K, 1j * omega)

    def closed_stiffness(self, side: int = 1, with_friction: bool = False) -> np.ndarray:
        """K with the setting spring engaged at the nonlinear DOF (gap closed)."""
        K = self.K.copy()
        if self.nonlinearity is not None:
            d = self.nonlinearity.dof - 1
            K[d, d] += self.nonlinearity.k2
        return K


def receptance_mck(M, C, K, s) -> np.ndarray:
    """(M s² + C s + K)⁻¹ on an array of Laplace points ``s`` (F,), vectorised: (F, n, n)."""
    s = np.asarray(s, dtype=complex)[:, None, None]
    return np.linalg.inv(M[None] * s**2 + C[None] * s + K[None])


def chain_stiffness(grounding, connecting) -> np.ndarray:
    """Stiffness matrix of a chain: DOF i grounded by ``grounding[i]``, i–i+1 joined by ``connecting[i]``."""
    grounding = np.asarray(grounding, dtype=float)
    connecting = np.asarray(connecting, dtype=float)
    n = grounding.size
    if connecting.size != n - 1:
        raise ConfigError(f"a chain of {n} masses needs {n - 1} connecting springs, got {connecting.size}")
    K = np.diag(grounding)
    for i, k in enumerate(connecting):
        K[i, i] += k
        K[i + 1, i + 1] += k
        K[i, i + 1] -= k
        K[i + 1, i] -= k
    return K


def _matrix(table: dict, key: str, n: int | None, where: str) -> np.ndarray:
    try:
        A = np.asarray(table[key], dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: [rig] {key} must be a square matrix of numbers") from None
    if A.ndim != 2 or A.shape[0] != A.shape[1] or (n is not None and A.shape[0] != n):
        raise ConfigError(f"{where}: [rig] {key} must be a square {n or 'n'}×{n or 'n'} matrix, got shape {A.shape}")
    return A


def rig_from_config(config: dict[str, Any], where: str = "<config>") -> Rig:
    """Build a :class:`Rig` from a parsed TOML mapping."""
    table = config.get("rig")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: no [rig] table")
    try:
        if "M" in table:
            M = _matrix(table, "M", None, where)
        else:
            M = np.diag(np.asarray(table["masses"], dtype=float))
        n = M.shape[0]
        if "K" in table:
            K = _matrix(table, "K", n, where)
        else:
            K = chain_stiffness(table["grounding_springs"], table.get("connecting_springs", []))
        if "C" in table:
            C = _matrix(table, "C", n, where)
        else:
            C = float(table.get("damping_beta", 0.0)) * K + float(table.get("damping_alpha", 0.0)) * M
    except KeyError as exc:
        raise ConfigError(f"{where}: [rig] needs {exc.args[0]!r} (or explicit M, K, C matrices)") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: [rig] holds a value that is not a number ({exc})") from None
    if K.shape != M.shape:
        raise ConfigError(f"{where}: [rig] M is {M.shape[0]}×{M.shape[0]} but K is {K.shape[0]}×{K.shape[0]}")
    for name, matrix in (("masses (M)", M), ("stiffnesses (K)", K), ("damping (C)", C)):
        if not np.all(np.isfinite(matrix)):
            raise ConfigError(f"{where}: [rig] {name} hold NaN or Inf: every value must be a finite number")
    if np.any(np.diag(M) <= 0):
        raise ConfigError(f"{where}: [rig] masses must be positive")
    if not np.allclose(K, K.T) or not np.allclose(M, M.T) or not np.allclose(C, C.T):
        raise ConfigError(f"{where}: [rig] M, C, K must be symmetric")

    nonlinearity = None
    nl = config.get("nonlinearity")
    if nl:
        raw = nl.get("dof")
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not float(raw).is_integer():
            raise ConfigError(f"{where}: [nonlinearity] dof = {raw!r} is not a DOF number (a whole number, e.g. dof = 3)")
        for key in ("gap", "gap_left", "gap_right", "k2", "eps"):
            value = nl.get(key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not np.isfinite(value)):
                raise ConfigError(f"{where}: [nonlinearity] {key} = {value!r} is not a finite number")
        try:
            dof = int(nl["dof"])
            gap_left = float(nl.get("gap_left", nl.get("gap")))
            gap_right = float(nl.get("gap_right", nl.get("gap")))
            k2 = float(nl["k2"])
            eps = float(nl.get("eps", 0.0))
        except KeyError as exc:
            raise ConfigError(f"{where}: [nonlinearity] needs {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: [nonlinearity] needs dof, gap (or gap_left and gap_right), k2 and eps as numbers") from None
        if not 1 <= dof <= n:
            raise ConfigError(f"{where}: [nonlinearity] dof = {dof} is outside the model's DOFs 1..{n}")
        if gap_left <= 0 or gap_right <= 0:
            raise ConfigError(f"{where}: [nonlinearity] gaps must be positive")
        if k2 < 0:
            raise ConfigError(f"{where}: [nonlinearity] k2 must not be negative")
        if not 0 <= eps < 1:
            raise ConfigError(f"{where}: [nonlinearity] eps must lie in [0, 1), got {eps}")
        nonlinearity = GapNonlinearity(dof, gap_left, gap_right, k2, eps)
    return Rig(M=M, C=C, K=K, nonlinearity=nonlinearity, name=str(table.get("name", "rig")), config=config)


def load_rig(path: str | Path) -> Rig:
    """Read a rig TOML file (see the module docstring)."""
    from . import tomlfile

    path = Path(path)
    config = tomlfile.load(path, "rig")
    rig = rig_from_config(config, where=str(path))
    rig.path = path
    return rig
