import importlib
import subprocess
import sys
import types

import kalibrot_pin


def test_every_public_name_resolves_and_none_is_a_module():
    for name in kalibrot_pin.__all__:
        importlib.import_module("kalibrot_pin.calibrate")  # a submodule named like a function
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
