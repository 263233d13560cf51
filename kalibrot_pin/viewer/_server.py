"""The live meshcat server: its web server bound to one address, and tied to its parent.

meshcat 0.3.2's own server (``meshcat.servers.zmqserver``) listens with tornado's
``app.listen(port)``, that is on EVERY interface (0.0.0.0 and [::]), although it prints a
127.0.0.1 URL; and it runs in a session of its own, so a parent killed by SIGKILL or
SIGHUP leaves it orphaned and listening. This module runs the same bridge
(``ZMQWebSocketBridge``: the ZMQ control socket on 127.0.0.1, the web server and its
websocket) with the web server bound to the given host only (loopback by default), and
exits when its parent goes away.

It runs as a child process: ``python -m kalibrot_pin.viewer._server --host H --parent PID
[--port P]``, stdin a pipe from the parent. It prints ``zmq_url=...`` and ``web_url=...``
(or ``error=...`` and exits 2), then serves until stdin reaches end of file (the parent
closed it, or died: the kernel closes a dead process's pipes) or its parent process
changes (the parent died while a forked copy of it holds the pipe). :func:`start_server`
is the parent's side.
"""

from __future__ import annotations

import argparse
import errno
import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

DEFAULT_HOST = "127.0.0.1"
"""The web server's address unless told otherwise: loopback only."""
FIRST_PORT = 7000
"""The first web port tried (meshcat's default); the next ones up to :data:`PORT_TRIES`."""
PORT_TRIES = 1000
START_TIMEOUT = 120.0
"""Seconds the parent waits for the server's URLs (imports are slow on a loaded machine)."""
WILDCARD_HOSTS = ("", "0.0.0.0", "::", "*")


def is_wildcard(host: str) -> bool:
    """Whether ``host`` means every interface (``0.0.0.0``, ``::`` or empty)."""
    return host.strip() in WILDCARD_HOSTS


def _url_host(host: str) -> str:
    """The host part of the URL to print for a server bound to ``host``."""
    if is_wildcard(host):
        return "127.0.0.1"  # reachable from this machine; other machines use its name
    return f"[{host}]" if ":" in host else host


# ----------------------------------------------------------------------------- child
def _watch_parent(parent: int) -> None:
    """Exit this process when stdin ends or the parent process ``parent`` is gone."""

    def stdin_closed() -> None:
        fd = sys.stdin.fileno()
        while True:
            try:
                if not os.read(fd, 4096):
                    break
            except OSError:
                break
        os._exit(0)

    def reparented() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=stdin_closed, name="parent-pipe", daemon=True).start()
    threading.Thread(target=reparented, name="parent-pid", daemon=True).start()


def _bind(host: str, port: int | None) -> tuple[list[Any], int]:
    """Listening sockets on ``host`` at ``port`` (or the first free port from 7000)."""
    from tornado.netutil import bind_sockets

    address = None if host.strip() in ("", "*") else host
    ports = [port] if port is not None else range(FIRST_PORT, FIRST_PORT + PORT_TRIES)
    last: OSError | None = None
    for p in ports:
        try:
            return bind_sockets(p, address=address), p
        except OSError as err:
            if err.errno != errno.EADDRINUSE:
                raise
            last = err
    assert last is not None
    raise last


def serve(host: str, port: int | None, parent: int) -> int:
    """Run the bridge with its web server on ``host``; returns the exit status."""
    _watch_parent(parent)
    try:
        import tornado.httpserver
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        sockets, bound_port = _bind(host, port)
    except (OSError, ValueError, UnicodeError) as err:
        print(f"error=cannot listen on {host!r}: {err}", flush=True)
        return 2

    class Bridge(ZMQWebSocketBridge):  # type: ignore[misc]
        """meshcat's bridge whose web app serves on the sockets bound above."""

        def make_app(self) -> Any:
            app = super().make_app()

            def listen(_port: int, **kwargs: Any) -> Any:
                server = tornado.httpserver.HTTPServer(app, **kwargs)
                server.add_sockets(sockets)
                return server

            app.listen = listen
            return app

    # the ZMQ control socket stays on loopback whatever the web host
    bridge = Bridge(host=DEFAULT_HOST, port=bound_port)
    bridge.web_url = f"http://{_url_host(host)}:{bound_port}/static/"
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    # nobody reads our output any more: a full pipe must never block the server
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        bridge.run()
    except KeyboardInterrupt:  # pragma: no cover - SIGINT of a terminal's process group
        pass
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the child process (see the module's docstring)."""
    parser = argparse.ArgumentParser(prog="kalibrot_pin.viewer._server")
    parser.add_argument("--host", default=DEFAULT_HOST)
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument("--parent", type=int, required=True)
    args = parser.parse_args(argv)
    return serve(args.host, args.port, args.parent)


# ---------------------------------------------------------------------------- parent
@dataclass
class ServerProcess:
    """A running server child: its process, its ZMQ and web URLs."""

    process: subprocess.Popen[bytes]
    zmq_url: str
    web_url: str

    def stop(self, timeout: float = 5.0) -> None:
        """Close the pipe (the server exits by itself), then terminate, then kill it."""
        proc = self.process
        if proc.stdin is not None:
            try:
                proc.stdin.close()
            except OSError:  # pragma: no cover - already broken
                pass
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:  # pragma: no cover - a stuck server
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout)
        if proc.stdout is not None:
            proc.stdout.close()


def _child_env() -> dict[str, str]:
    """The environment of the child: ours, with kalibrot_pin's and meshcat's folders first."""
    import meshcat

    import kalibrot_pin

    env = dict(os.environ)
    dirs = [
        os.path.dirname(os.path.dirname(os.path.abspath(m.__file__ or "")))
        for m in (kalibrot_pin, meshcat)
    ]
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([*dirs, *([old] if old else [])]))
    return env


def _read_line(proc: subprocess.Popen[bytes], deadline: float) -> str:
    """One line of the child's stdout, or "" when it ended or the deadline passed."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0:
            return ""
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            continue
        chunk = os.read(fd, 1)  # byte by byte: nothing after the line is consumed
        if not chunk:
            break
        buf += chunk
    return buf.decode("utf-8", errors="replace").strip()


def start_server(
    host: str = DEFAULT_HOST, port: int | None = None, timeout: float = START_TIMEOUT
) -> ServerProcess:
    """Start the server child and wait for its URLs.

    Args:
        host: Address of the web server (loopback by default; ``0.0.0.0`` or ``::``: every
            interface).
        port: Web port (None: the first free one from 7000).
        timeout: Seconds to wait for the server [s].

    Raises:
        OSError: The server could not listen there, or did not start.
    """
    args = [sys.executable, "-u", "-m", "kalibrot_pin.viewer._server", "--host", host]
    args += ["--parent", str(os.getpid())]
    if port is not None:
        args += ["--port", str(port)]
    proc = subprocess.Popen(
        args,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=_child_env(),
        start_new_session=True,  # a terminal's Ctrl-C reaches the parent, which stops us
    )
    deadline = time.monotonic() + timeout
    lines: dict[str, str] = {}
    while "web_url" not in lines:
        line = _read_line(proc, deadline)
        key, _, value = line.partition("=")
        if key in ("zmq_url", "web_url", "error"):
            lines[key] = value
        if "error" in lines or not line:
            break
    if "web_url" not in lines or "zmq_url" not in lines:
        server = ServerProcess(proc, "", "")
        server.stop(timeout=1.0)
        why = lines.get("error") or (
            f"it exited with status {proc.returncode}"
            if proc.returncode
            else f"no answer within {timeout:g} s"
        )
        raise OSError(f"the meshcat server did not start: {why}")
    return ServerProcess(proc, lines["zmq_url"], lines["web_url"])


if __name__ == "__main__":
    sys.exit(main())
