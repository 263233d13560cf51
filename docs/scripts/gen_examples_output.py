"""Refresh the console output shown in examples/README.md by running every example.

Usage: ``python docs/scripts/gen_examples_output.py`` (from the repository root). Each
``## `NAME.py` `` section's console block is replaced by the actual output of
``python examples/NAME.py --out NAME-out`` run in a temporary directory.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "examples" / "README.md"


def run(name: str) -> str:
    """Console output (stdout then stderr) of one example."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(ROOT / "examples" / name), "--out", f"{Path(name).stem}-out"]
        res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, check=True)
    return res.stdout + res.stderr


def main() -> None:
    """Rewrite the console blocks of examples/README.md."""
    text = README.read_text(encoding="utf-8")

    def replace(m: re.Match[str]) -> str:
        name = m.group(1)
        out = run(name).rstrip("\n")
        return f"## `{name}`\n\n```console\n$ python examples/{name} --out {Path(name).stem}-out\n{out}\n```"

    new = re.sub(r"## `(\w+\.py)`\n\n```console\n.*?```", replace, text, flags=re.S)
    README.write_text(new, encoding="utf-8")
    print(f"wrote {README}")


if __name__ == "__main__":
    main()
