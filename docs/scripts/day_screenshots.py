"""The pictures of docs/day.md: the report and the plan's view of the engineer's day (chromium).

Runs ``examples/engineers_day.py`` in a temporary folder and takes headless-Chromium
screenshots of its report (``day/report/index.html``) and of the plan's 3-D view
(``day/plan.html``) into ``docs/img/day-report.png`` and ``docs/img/day-plan.png``. Needs
Debian's ``chromium``. Usage: ``python docs/scripts/day_screenshots.py``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))  # browser.py: the chromium helpers of the tests


def _small_png(path: Path) -> Path:
    """The screenshot with 128 colours (a third of the size, the same to the eye)."""
    from PIL import Image

    Image.open(path).convert("RGB").quantize(colors=128).save(path, optimize=True)
    return path


def main() -> None:
    """Run the day, take the two screenshots."""
    import browser

    with tempfile.TemporaryDirectory() as tmp:
        script = ROOT / "examples" / "engineers_day.py"
        subprocess.run([sys.executable, str(script), "--out", "day"], cwd=tmp, check=True,
                       capture_output=True)  # fmt: skip
        day = Path(tmp) / "day"
        for page, name, height in (
            ("report/index.html", "day-report", 1100),
            ("plan.html", "day-plan", 800),
        ):
            out = ROOT / "docs" / "img" / f"{name}.png"
            _small_png(browser.screenshot(day / page, out, width=1280, height=height))
            print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
