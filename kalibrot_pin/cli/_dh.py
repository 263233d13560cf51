"""``kalibrot-pin dh``: the DH table of a URDF chain or DH model."""

from __future__ import annotations

import argparse
import json
from typing import Any

from kalibrot_pin.cli._common import _add_robot_options, _load_robot, examples

EXAMPLES = (
    "kalibrot-pin dh --robot ur5",
    "kalibrot-pin dh --urdf kalibrot-demo/ur5_calibrated.urdf --tip tool0 --json",
    "kalibrot-pin dh --robot panda --tip panda_hand --convention modified",
)
"""The command lines that end ``dh --help`` (run by tests/test_help_examples.py)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``dh`` command to ``sub``."""
    dh = sub.add_parser(
        "dh",
        help="print the DH table of a URDF chain",
        description="Print the DH table (and base/tool transforms) of a URDF chain or DH model.",
        **examples(*EXAMPLES),
    )
    _add_robot_options(dh, trees=False)
    dh.add_argument("--json", action="store_true", help="print the DH model file (docs/formats.md)")
    dh.set_defaults(func=_cmd_dh)


def _cmd_dh(args: argparse.Namespace) -> int:
    import numpy as np

    robot = _load_robot(args, trees=False)
    model = robot.model
    if args.json:
        from kalibrot_pin.data.model_file import dh_model_to_dict

        print(json.dumps(dh_model_to_dict(model), indent=1))
        return 0
    hay = set(
        getattr(robot.chain, "hayati_links", ()) or [i + 1 for i, h in enumerate(model.hayati) if h]
    )
    print(
        f"{model.name}: {model.n_joints} joints, {model.convention} DH (lengths in m, angles in rad)"
    )
    print(
        f"{'#':>2} {'joint':<22} {'type':<9} {'d / beta':>12} {'theta':>12} {'a':>12} {'alpha':>12}"
    )
    for i in range(model.n_joints):
        d, th, a, al = model.params[i]
        tag = " (Hayati: beta)" if (i + 1) in hay else ""
        print(
            f"{i + 1:>2} {model.joint_names[i]:<22} {model.joint_types[i]:<9} "
            f"{d:>12.6f} {th:>12.6f} {a:>12.6f} {al:>12.6f}{tag}"
        )
    np.set_printoptions(precision=6, suppress=True)
    chain = robot.chain
    if chain is not None and chain.base_link == chain.root_link:
        print(f"world frame: the URDF root link {chain.root_link!r} (the chain's base link)")
    elif chain is not None:
        print(
            f"world frame: the URDF root link {chain.root_link!r}; the chain's base link "
            f"{chain.base_link!r} in it (T_world_base, joints in between at 0):"
        )
        print(np.array2string(chain.base_link_pose))
    print("base (T_world_0):")
    print(np.array2string(model.base))
    print("tool (T_n_tool):")
    print(np.array2string(model.tool))
    return 0
