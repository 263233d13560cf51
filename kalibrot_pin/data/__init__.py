"""Measurements in and out: the :class:`MeasurementSet`, socket recordings, simulation.

The file formats have their own subpackages: :mod:`kalibrot_pin.data.csv` (the
measurement CSV), :mod:`kalibrot_pin.data.model_file` (the DH-model JSON) and
:mod:`kalibrot_pin.data.datasets` (dataset folders); the Kalibrot paper's protocol and its
three robots are in :mod:`kalibrot_pin.data.paper`. Every JSON file is read by the one strict
reader :func:`read_json` (:mod:`kalibrot_pin.data.json_file`).
"""

from __future__ import annotations

from kalibrot_pin.data.json_file import JSON_MAX_DEPTH, JSON_MAX_INT_DIGITS, loads_json, read_json
from kalibrot_pin.data.measurements import LABEL_COLUMNS, MeasurementSet
from kalibrot_pin.data.simulate import (
    DEFAULT_PRISMATIC_RANGE,
    DEFAULT_REVOLUTE_RANGE,
    perturb_model,
    random_configurations,
    simulate_fixed_points,
    simulate_measurements,
    simulate_plane_contacts,
)
from kalibrot_pin.data.sockets import SOCKET_PATTERN, parse_distance, read_sockets, with_distances

__all__ = [
    "DEFAULT_PRISMATIC_RANGE",
    "DEFAULT_REVOLUTE_RANGE",
    "JSON_MAX_DEPTH",
    "JSON_MAX_INT_DIGITS",
    "LABEL_COLUMNS",
    "MeasurementSet",
    "SOCKET_PATTERN",
    "loads_json",
    "parse_distance",
    "perturb_model",
    "random_configurations",
    "read_json",
    "read_sockets",
    "with_distances",
    "simulate_fixed_points",
    "simulate_measurements",
    "simulate_plane_contacts",
]
