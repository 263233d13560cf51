"""Headless chromium helpers for tests: screenshot a page, dump its DOM after scripts ran.

Debian's ``chromium`` (``apt-get install -y chromium``) with SwiftShader WebGL renders
meshcat pages headless. Every call uses a fresh throw-away profile directory and a
timeout; the browser process is waited for (no process is left behind).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a chromium executable, or None (``KALIBROT_CHROMIUM`` overrides)."""
    env = os.environ.get("KALIBROT_CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _flags(profile: str, width: int, height: int, budget_ms: int) -> list[str]:
    return [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        f"--window-size={width},{height}",
        f"--virtual-time-budget={budget_ms}",
    ]


def _run(args: list[str], timeout: float) -> subprocess.CompletedProcess[bytes]:
    exe = find_chromium()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (apt-get install -y chromium)")
    with tempfile.TemporaryDirectory(prefix="kalibrot-chromium-") as profile:
        cmd = [exe, *_flags(profile, *args[:3]), *args[3:]]  # type: ignore[arg-type]
        return subprocess.run(cmd, capture_output=True, timeout=timeout, check=False)


def screenshot(
    page: str | os.PathLike[str],
    out_png: str | os.PathLike[str],
    *,
    width: int = 1280,
    height: int = 900,
    budget_ms: int = 20000,
    timeout: float = 90.0,
) -> Path:
    """Render ``page`` (a local HTML file) headless and save a PNG screenshot; returns its path."""
    out = Path(out_png).resolve()
    url = Path(page).resolve().as_uri()
    res = _run([width, height, budget_ms, f"--screenshot={out}", url], timeout)  # type: ignore[list-item]
    if not out.exists():
        raise RuntimeError(
            f"chromium made no screenshot (rc {res.returncode}): {res.stderr[-2000:]!r}"
        )
    return out


def dump_dom(page: str | os.PathLike[str], *, budget_ms: int = 10000, timeout: float = 90.0) -> str:
    """The page's DOM (serialised HTML) after its scripts ran, from ``--dump-dom``."""
    url = Path(page).resolve().as_uri()
    res = _run([1280, 900, budget_ms, "--dump-dom", url], timeout)  # type: ignore[list-item]
    return res.stdout.decode("utf-8", errors="replace")
