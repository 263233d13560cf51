"""Measurements in and out: the :class:`MeasurementSet`, socket recordings, simulation, ROS bags.

ROS bags (:func:`import_bag`, :mod:`kalibrot_pin.data.bags`) need ``rosbags``
(``pip install -e '.[ros]'``), imported when a bag is read. The file formats have their own subpackages: :mod:`kalibrot_pin.data.csv` (the
measurement CSV), :mod:`kalibrot_pin.data.model_file` (the DH-model JSON) and
:mod:`kalibrot_pin.data.datasets` (dataset folders); the Kalibrot paper's protocol and its
three robots are in :mod:`kalibrot_pin.data.paper`. Every JSON file is read by the one strict
reader :func:`read_json` (:mod:`kalibrot_pin.data.json_file`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from kalibrot_pin.data.json_file import JSON_MAX_DEPTH, JSON_MAX_INT_DIGITS, loads_json, read_json
from kalibrot_pin.data.measurements import LABEL_COLUMNS, MeasurementSet

# simulation, socket recordings and ROS bags: imported on first attribute access (PEP 562)
_LAZY = {
    "BagImport": "kalibrot_pin.data.bags",
    "BagWindows": "kalibrot_pin.data.bags",
    "MeasureTopic": "kalibrot_pin.data.bags",
    "OffsetEstimate": "kalibrot_pin.data.bags",
    "PointRange": "kalibrot_pin.data.bags",
    "StillOptions": "kalibrot_pin.data.bags",
    "import_bag": "kalibrot_pin.data.bags",
    "windows_path": "kalibrot_pin.data.bags",
    "DEFAULT_PRISMATIC_RANGE": "kalibrot_pin.data.simulate",
    "DEFAULT_REVOLUTE_RANGE": "kalibrot_pin.data.simulate",
    "perturb_model": "kalibrot_pin.data.simulate",
    "random_configurations": "kalibrot_pin.data.simulate",
    "reach_points": "kalibrot_pin.data.simulate",
    "simulate_fixed_points": "kalibrot_pin.data.simulate",
    "simulate_measurements": "kalibrot_pin.data.simulate",
    "simulate_plane_contacts": "kalibrot_pin.data.simulate",
    "SOCKET_PATTERN": "kalibrot_pin.data.sockets",
    "parse_distance": "kalibrot_pin.data.sockets",
    "read_sockets": "kalibrot_pin.data.sockets",
    "with_distances": "kalibrot_pin.data.sockets",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from kalibrot_pin.data.bags import (
        BagImport,
        BagWindows,
        MeasureTopic,
        OffsetEstimate,
        PointRange,
        StillOptions,
        import_bag,
        windows_path,
    )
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
    from kalibrot_pin.data.sockets import (
        SOCKET_PATTERN,
        parse_distance,
        read_sockets,
        with_distances,
    )


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kalibrot_pin.data' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "BagImport",
    "BagWindows",
    "DEFAULT_PRISMATIC_RANGE",
    "DEFAULT_REVOLUTE_RANGE",
    "JSON_MAX_DEPTH",
    "JSON_MAX_INT_DIGITS",
    "LABEL_COLUMNS",
    "MeasureTopic",
    "MeasurementSet",
    "OffsetEstimate",
    "PointRange",
    "SOCKET_PATTERN",
    "StillOptions",
    "import_bag",
    "loads_json",
    "parse_distance",
    "perturb_model",
    "random_configurations",
    "reach_points",
    "read_json",
    "read_sockets",
    "windows_path",
    "with_distances",
    "simulate_fixed_points",
    "simulate_measurements",
    "simulate_plane_contacts",
]
