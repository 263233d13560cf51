"""An HTML report of a calibration: a first screen that answers, figures, tables, 3-D scene.

:func:`write_report` writes, into one directory::

    index.html              the first screen: the verdict (converged? held-out error against
                            the noise level the fit estimated, warnings), errors before and
                            after, what changed in the URDF (joint origins in mm and deg with
                            their 1-sigma std) and what the data could not tell; then the
                            figures with their captions, the parameter table (mm, deg), the
                            solver's figures and the 3-D scene
    parameters.png          change of each estimated parameter (mm, deg) with +-2 sigma
    parameter_errors.png    estimate minus the true value (when the true values are known)
    configuration_errors.png  error per held-out configuration against the noise level
    residuals.png           residual histograms before / after (and held-out), per unit
    convergence.png         cost per iteration (log)
    singular_values.png     what the data can see: singular values as bars
    identification.png      identification matrix (when some parameters were held)
    scene.html              self-contained meshcat scene (nominal grey, calibrated orange)

The inputs are duck-typed: ``result`` is a :class:`~kalibrot_pin.results.result.CalibrationResult`
or the dictionary of its ``to_dict()`` (RESULT.json); missing keys leave out the matching
part. Residuals before calibration, the singular values, the std of the URDF changes and the
scene need the result object (or explicit ``residuals`` / robots).
"""

from __future__ import annotations

from kalibrot_pin.report._inputs import result_dict
from kalibrot_pin.report._verdict import AT_NOISE, CLOSE_TO_NOISE, DISAGREE, Verdict, judge
from kalibrot_pin.report._write import ReportFiles, write_report

__all__ = [
    "AT_NOISE",
    "CLOSE_TO_NOISE",
    "DISAGREE",
    "ReportFiles",
    "Verdict",
    "judge",
    "result_dict",
    "write_report",
]
