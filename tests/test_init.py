import importlib
import subprocess
import sys
import types

import kalibrot_pin


def test_every_public_name_resolves_and_none_is_a_module():
    for name in kalibrot_pin.__all__:
        value = getattr(kalibrot_pin, name)
        assert not isinstance(value, types.ModuleType), name
    assert callable(kalibrot_pin.calibrate)


def test_import_stays_light():
    code = (
        "import sys, kalibrot_pin; "
        "heavy = [m for m in ('pinocchio', 'matplotlib', 'meshcat', 'proxsuite', 'scipy') "
        "if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_facade_re_exports_each_name_from_its_subpackage():
    """Every top-level name is the same object as in the subpackage that defines it."""
    for name in kalibrot_pin.__all__:
        if name == "__version__":
            continue
        value = getattr(kalibrot_pin, name)
        home = getattr(value, "__module__", "")
        assert home.startswith("kalibrot_pin."), name
        parts = home.split(".")
        owners = [".".join(parts[:k]) for k in range(2, len(parts) + 1)]
        assert any(name in getattr(importlib.import_module(o), "__all__", ()) for o in owners), (
            f"{name}: none of {owners} exports it"
        )


def test_the_command_line_parser_stays_light():
    """``kalibrot-pin --help`` builds every subcommand's parser without the results, the
    analysis, the solvers or scipy (they are imported by the command that runs; the problem
    is, for the measurement types' options in the registry)."""
    code = (
        "import sys; from kalibrot_pin.cli import get_argument_parser; get_argument_parser(); "
        "heavy = [m for m in ('kalibrot_pin.results', 'kalibrot_pin.solvers', "
        "'kalibrot_pin.analysis', 'scipy', 'matplotlib', 'pinocchio') "
        "if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_unit_choices_of_the_command_line_are_the_readers_units():
    from kalibrot_pin.cli._common import ANGLE_UNIT_CHOICES, LENGTH_UNIT_CHOICES
    from kalibrot_pin.data.csv import ANGLE_UNITS, LENGTH_UNITS

    assert set(LENGTH_UNIT_CHOICES) == set(LENGTH_UNITS)
    assert set(ANGLE_UNIT_CHOICES) == set(ANGLE_UNITS)


def test_a_tracker_calibration_does_not_import_scipy():
    """A whole tracker calibration (data checks, fit, base parameters, held-out error) runs
    without scipy: importing ``scipy.linalg`` alone costs about a fifth of W2's 63,500-point
    run, which is why ``qr_pivots`` is numpy (checked against scipy in test_geometry)."""
    code = """
import sys, warnings
import numpy as np
from kalibrot_pin import calibrate
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.paper import paper_kuka
model = paper_kuka().true
truth = perturb_model(model, rng=1)
data = simulate_measurements(truth, random_configurations(model, 80, rng=2),
                             noise_position=1e-4, rng=3)
test = simulate_measurements(truth, random_configurations(model, 30, rng=4),
                             noise_position=1e-4, rng=5)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    result = calibrate(model, data, test=test)
print(result.success, result.rank > 0, [m for m in sys.modules if m.split(".")[0] == "scipy"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True", "[]"], out.stdout + out.stderr
