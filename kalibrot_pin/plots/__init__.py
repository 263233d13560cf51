"""Matplotlib figures of a calibration (the paper's Figures 3 to 6).

Every function takes plain arrays (so it does not depend on the result type), draws on
an optional ``ax`` and returns it (or the :class:`~matplotlib.figure.Figure` for
multi-panel plots). Figures are created with :class:`matplotlib.figure.Figure`, not
through ``pyplot``: nothing is ever shown, no global state is touched and any backend
works headless. :func:`save_figure` writes PNG and SVG files atomically.

Units: :func:`plot_parameters` and :func:`plot_parameter_errors` plot parameters in their
SI units (m for lengths, rad for angles); :func:`plot_parameter_changes` takes values already
in the units to show (mm, deg) with one panel per unit; the residual plots take a ``scale``
and ``unit`` (e.g. ``1e3`` and ``"mm"``), or one per component.
:func:`plot_residual_distributions` is the report's: before and after on a log axis per
configuration, and each axis after calibration on its own bins.
"""

from __future__ import annotations

from kalibrot_pin.plots._figure import save_figure
from kalibrot_pin.plots._fit import (
    plot_configuration_errors,
    plot_convergence,
    plot_observability,
    plot_residuals,
    plot_singular_values,
)
from kalibrot_pin.plots._parameters import BOUND_COLOR as BOUND_COLOR
from kalibrot_pin.plots._parameters import FINAL_STYLE as FINAL_STYLE
from kalibrot_pin.plots._parameters import INITIAL_STYLE as INITIAL_STYLE
from kalibrot_pin.plots._parameters import TRUE_STYLE as TRUE_STYLE
from kalibrot_pin.plots._parameters import (
    parameter_group,
    plot_identification_matrix,
    plot_parameter_changes,
    plot_parameter_errors,
    plot_parameters,
)
from kalibrot_pin.plots._residuals import plot_residual_distributions
from kalibrot_pin.plots._robot import plot_robot

__all__ = [
    "parameter_group",
    "plot_configuration_errors",
    "plot_convergence",
    "plot_identification_matrix",
    "plot_observability",
    "plot_parameter_changes",
    "plot_parameter_errors",
    "plot_parameters",
    "plot_residual_distributions",
    "plot_residuals",
    "plot_robot",
    "plot_singular_values",
    "save_figure",
]
