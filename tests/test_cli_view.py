"""`kalibrot-pin view` serves a live meshcat scene, prints its URL and stops cleanly."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest


def _meshcat_servers() -> int:
    out = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    return sum("meshcat" in line and "server" in line for line in out.splitlines())


@pytest.mark.slow
def test_live_view_prints_url_serves_the_page_and_stops_on_sigterm():
    before = _meshcat_servers()
    proc = subprocess.Popen(
        [sys.executable, "-m", "kalibrot_pin", "view", "--robot", "ur5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # blocks until the URL is printed
        m = re.search(r"(http://127\.0\.0\.1:\d+/static/)", line)
        assert m, line + proc.stderr.read()
        deadline = time.time() + 20
        while True:
            try:
                with urllib.request.urlopen(m.group(1), timeout=5) as resp:
                    assert resp.status == 200
                    assert b"<html" in resp.read(2000).lower()
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(1.0)
    assert _meshcat_servers() <= before
