"""Measurements in and out: the :class:`MeasurementSet` value type and simulated campaigns.

The file formats have their own subpackages: :mod:`kalibrot_pin.data.csv` (the
measurement CSV), :mod:`kalibrot_pin.data.model_file` (the DH-model JSON) and
:mod:`kalibrot_pin.data.datasets` (dataset folders); the Kalibrot paper's protocol and its
three robots are in :mod:`kalibrot_pin.data.paper`.
"""

from __future__ import annotations

from kalibrot_pin.data.measurements import LABEL_COLUMNS, MeasurementSet
from kalibrot_pin.data.simulate import (
    DEFAULT_PRISMATIC_RANGE,
    DEFAULT_REVOLUTE_RANGE,
    perturb_model,
    random_configurations,
    reach_points,
    simulate_fixed_points,
    simulate_measurements,
    simulate_plane_contacts,
)

__all__ = [
    "DEFAULT_PRISMATIC_RANGE",
    "DEFAULT_REVOLUTE_RANGE",
    "LABEL_COLUMNS",
    "MeasurementSet",
    "perturb_model",
    "random_configurations",
    "reach_points",
    "simulate_fixed_points",
    "simulate_measurements",
    "simulate_plane_contacts",
]
