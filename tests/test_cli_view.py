"""`kalibrot-pin view` serves a live meshcat scene, prints its URL and stops cleanly."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest


def _children(pid: int) -> list[tuple[int, str]]:
    """(pid, command line) of the live child processes of ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # the process ended meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append((int(entry.name), cmdline))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return state[state.rindex(")") + 2] != "Z"


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_live_view_prints_url_serves_the_page_and_stops_on_sigterm():
    proc = subprocess.Popen(
        [sys.executable, "-m", "kalibrot_pin", "view", "--robot", "ur5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    servers: list[int] = []
    try:
        line = proc.stdout.readline()  # blocks until the URL is printed
        m = re.search(r"(http://127\.0\.0\.1:(\d+)/static/)", line)
        assert m, line + proc.stderr.read()
        port = int(m.group(2))
        # the meshcat server this command started: its own child process
        servers = [p for p, cmd in _children(proc.pid) if "meshcat.servers.zmqserver" in cmd]
        assert len(servers) == 1, _children(proc.pid)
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
        # after the command exits, its server is gone and its port is closed
        deadline = time.time() + 10
        while _alive(servers[0]) and time.time() < deadline:
            time.sleep(0.2)
        assert not _alive(servers[0])
        assert not _port_open(port)
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in servers:  # never leave the server behind, even on failure
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
