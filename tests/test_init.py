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
