"""The receptance-based feedback-linearising controller, eqs (22)–(25), and its sampled-data analysis.

Control law (DESIGN.md point 7)
-------------------------------
Sign convention: M ẍ + C ẋ + K x + f_nl = f_ext + B u, with the actuated DOFs (index set A,
collocated with the measured outputs, so T = I in eqs 17–20) and the others U.
The controller never sees M, C, K: it uses the dynamic-stiffness fit of the actuated rows of
the *measured* receptance, Z(s) = H(s)⁻¹ ≈ m s² + c s + k per entry (Fig. 6,
``/modal/dynamic_stiffness/{m,c,k}`` of modal.h5).

Eq (22) in the mass-normalised displacement-and-velocity form. Eq (22) reads
u = B₁⁻¹[ũ + (H̃⁻¹)₁₁ z₁ + (H̃⁻¹)₁₂ z₂ − diag(s²) z₁]. With (H̃⁻¹)₁₁ ≈ m_AA s² + c_AA s + k_AA
and (H̃⁻¹)₁₂ ≈ c_AU s + k_AU (the off-diagonal masses of a lumped rig vanish, and the
experiment fed back displacements and velocities only), the acceleration terms are kept
out of u by scaling the artificial input with the fitted mass: ũ = m_AA ũ′, and the
s² z₁ of eq (22) multiplied by m_AA cancels m_AA s² z₁. What is left is

    u = c_A: ẋ + k_A: x − m_AA (F ẋ_A + G x_A)  (+ f_nl when the nonlinearity is on a DOF of A)

which turns the actuated rows into m_AA (s² + F s + G) z₁ = f_ext,A, i.e. eq (23) with the pole
placement of eq (24) ũ′ = −(F s + G) z₁ and, eq (25), F = diag(f̄_k), G = diag(ḡ_k),
f̄_k = −(μ_k + μ_k*) = 2ζ_kω_k, ḡ_k = μ_k μ_k* = ω_k². The closed-loop receptance of the
actuated DOF is then 1 / (m (s² + 2ζω s + ω²)): a single mode at the assigned f_n, ζ.

The loop as built (DESIGN.md point 8, Fig. 3)
---------------------------------------------
Displacements are sampled at ``rate`` (10 kHz), velocities are backward differences of them,
a Butterworth low-pass (21 Hz; order and place configurable) may filter the velocities, all
sensor signals or the command, a transport/computation delay of ``delay_samples`` samples
follows the control law, then the saturator (force limit) and the actuator: ideal (the
command is the force) or a shaker force-controlled by an inner PD loop (with feed-forward)
around a second-order shaker model. Each piece is a discrete linear block
(:class:`LoopBlocks`) used both by the simulation (:mod:`recepfl.closedloop`) and by the
sampled-data prediction :func:`predict`, which closes those blocks around the plant
discretised exactly (zero-order hold) at the controller rate with the gaps open.

The package, one module per responsibility (every name below is importable from
``recepfl.control`` as before the split):

==========  ===================================================================================
law         eqs (22)–(25): :func:`pole_assignment_gains`, :func:`assigned_poles`,
            :class:`Controller`, :func:`design_controller`, :func:`dynamic_stiffness_from_stored`
loop        :class:`LoopConfig` ([loop]), :class:`ShakerModel`, :func:`loop_blocks` and its blocks,
            :func:`check_rate`, :func:`continuous_rig`
prediction  the plant discretised exactly, :func:`closed_loop_matrix`, :func:`predict`,
            :func:`zero_dynamics_poles`, :func:`assigned_mode_of`
==========  ===================================================================================
"""

from ..errors import UnstableError
from .butterworth import lowpass_sections, section_state_space
from .law import Controller, assigned_poles, assigned_reference, design_controller, dynamic_stiffness_from_stored, pole_assignment_gains
from .loop import (
    ACTUATORS,
    FILTER_KINDS,
    FILTER_PLACES,
    LoopBlocks,
    LoopConfig,
    ShakerModel,
    butterworth_block,
    check_rate,
    continuous_rig,
    loop_blocks,
    loop_from_table,
    nyquist_rate,
    series_block,
    shaker_block,
)
from .prediction import (
    Prediction,
    assigned_mode_of,
    closed_loop_matrix,
    plant_discrete,
    plant_state_space,
    poles_of,
    predict,
    sampled_closed_loop,
    zero_dynamics_poles,
)

__all__ = [
    "ACTUATORS", "FILTER_KINDS", "FILTER_PLACES", "Controller", "LoopBlocks", "LoopConfig",
    "Prediction", "ShakerModel", "UnstableError", "assigned_poles", "butterworth_block",
    "assigned_mode_of", "assigned_reference", "check_rate", "closed_loop_matrix", "poles_of", "zero_dynamics_poles", "continuous_rig", "design_controller",
    "dynamic_stiffness_from_stored", "loop_blocks", "loop_from_table", "nyquist_rate",
    "plant_discrete", "plant_state_space", "pole_assignment_gains", "predict", "sampled_closed_loop",
    "lowpass_sections", "section_state_space", "series_block", "shaker_block",
]
