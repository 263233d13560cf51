"""The DH model JSON format ``kalibrot-pin/dh-model@1`` (read, write, dict conversion).

A file holds one :class:`~kalibrot_pin.model.dh.DHModel` plus, optionally, per-parameter bounds
and an "estimate" mask for calibration. The format is specified in ``docs/formats.md``::

    {
      "format": "kalibrot-pin/dh-model@1",
      "name": "planar_3r",
      "convention": "standard",
      "units": {"length": "m", "angle": "rad"},
      "base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]},
      "tool": {"xyz": [0, 0, 0.1], "quat_xyzw": [0, 0, 0, 1]},
      "joints": [
        {"name": "q1", "type": "revolute", "d": 0, "theta": 0, "a": 1, "alpha": 0,
         "limits": [-3.14, 3.14], "bounds": {"a": [0.9, 1.1]}, "estimate": ["theta", "a"]},
        {"name": "q2", "type": "revolute", "hayati": true,
         "beta": 0, "theta": 0, "a": 0.5, "alpha": 0}
      ]
    }

Lengths are in ``units.length`` (``m`` or ``mm``), angles in ``units.angle`` (``rad`` or
``deg``); they are converted to metres and radians on reading. Unknown keys are errors (a
typo must not pass silently); every error names the file, the joint (index and name) and the
key.
"""

from __future__ import annotations

# the reader and the writer live in private modules; this module is the public entry point
from kalibrot_pin.data.model_file._read import dh_model_from_dict, loads_dh_model, read_dh_model
from kalibrot_pin.data.model_file._spec import FORMAT, DHModelSpec
from kalibrot_pin.data.model_file._write import dh_model_to_dict, write_dh_model

__all__ = [
    "FORMAT",
    "DHModelSpec",
    "dh_model_from_dict",
    "dh_model_to_dict",
    "loads_dh_model",
    "read_dh_model",
    "write_dh_model",
]
