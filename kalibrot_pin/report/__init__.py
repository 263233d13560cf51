"""An HTML report of a calibration: summary tables, figures (PNG + SVG) and the 3-D scene.

:func:`write_report` writes, into one directory::

    index.html          summary, errors before/after (train and test), parameter table,
                        observability, solver and timing; embeds the figures, links the scene
    parameters.png/svg  initial vs calibrated parameters with their bounds
    convergence.png/svg cost per iteration (log)
    observability.png/svg  observability indices per iteration
    identification.png/svg identification matrix (when available)
    residuals_train.png/svg (and residuals_test) residual histograms before / after
    parameter_errors.png/svg   when the true parameters are known (synthetic data)
    scene.html          self-contained meshcat scene (nominal grey, calibrated orange)

The inputs are duck-typed: ``result`` is a :class:`~kalibrot_pin.results.result.CalibrationResult`
or the dictionary of its ``to_dict()`` (keys ``parameters``, ``train``, ``test``,
``solver``, ``iterations``, ``message``, ``history``, ``observability``, ``rank``,
``timings``); missing keys leave out the matching part. Residuals before calibration
and the scene need the result object (or explicit ``residuals`` / robots).
"""

from __future__ import annotations

from kalibrot_pin.report._inputs import result_dict
from kalibrot_pin.report._write import ReportFiles, write_report

__all__ = ["ReportFiles", "result_dict", "write_report"]
