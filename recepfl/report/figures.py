"""The table of figures of a report: name → (compute function, stage files it needs)."""

from __future__ import annotations

from .figures_closedloop import (figure_assigned_vs_achieved, figure_compensated, figure_closed_loop_assigned, figure_closed_loop_frf,
                                 figure_closed_loop_phase, figure_internal_dynamics, figure_loop_as_built,
                                 figure_time_responses)
from .figures_fit import figure_dynamic_stiffness, figure_frf_fit, figure_stabilisation
from .figures_identify import figure_identified
from .figures_nonlinear import figure_stepped_sine, figure_sweep
from .figures_robust import figure_robust_closed_loop, figure_robust_margin, figure_robust_modal
from .figures_zerodyn import figure_zero_dynamics_frf, figure_zero_dynamics_poles
from .spec import FigureSpec
from .study import Study, compute_available

#: figure name → (compute function, stage files it needs)
FIGURES = {
    "fig05_frf_measured_vs_synthesised": (figure_frf_fit, ("frf", "modal")),
    "fig06_dynamic_stiffness": (figure_dynamic_stiffness, ("modal",)),
    "stabilisation_diagram": (figure_stabilisation, ("modal",)),
    "robust_modal_spread": (figure_robust_modal, ("robust",)),
    "fig07_frf_matrix_over_amplitude": (figure_sweep, ("sweep",)),
    "stepped_sine_check": (figure_stepped_sine, ("sweep",)),
    "identified_nonlinearity": (figure_identified, ("nl",)),
    "fig08_zero_dynamics_frf": (figure_zero_dynamics_frf, ("zerodyn",)),
    "fig09_zero_dynamics_poles": (figure_zero_dynamics_poles, ("zerodyn",)),
    "fig09_robust_zero_dynamics_margin": (figure_robust_margin, ("robust",)),
    "fig10_zero_dynamics_poles_zoom": (lambda s: figure_zero_dynamics_poles(s, zoom=True), ("zerodyn",)),
    "fig11_closed_loop_frf": (figure_closed_loop_frf, ("sim",)),
    "fig12_closed_loop_frf_assigned": (figure_closed_loop_assigned, ("sim", "modal")),
    "fig13_assigned_vs_achieved": (figure_assigned_vs_achieved, ("sim",)),
    "fig13_loop_as_built": (figure_loop_as_built, ("sim_loop",)),
    "fig13_compensated": (figure_compensated, ("sim_comp",)),
    "fig13_robust_closed_loop_zeta": (figure_robust_closed_loop, ("robust",)),
    "fig14_closed_loop_phase": (figure_closed_loop_phase, ("sim",)),
    "fig15_time_responses": (figure_time_responses, ("sim",)),
    "fig16_internal_dynamics_H13": (figure_internal_dynamics, ("sim",)),
}


def compute_figures(study: Study) -> tuple[list[FigureSpec], list[str]]:
    """Every figure whose stage files are present, and a note for each one dropped."""
    specs, notes = compute_available(FIGURES, study, "{name}", "drawn", errors=(KeyError, ValueError))
    return list(specs.values()), notes
