"""The recorded meshcat scene: replayed into a live server or written as a static page."""

from __future__ import annotations

import base64
import contextlib
import gc
import html as html_lib
import io
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.viewer._server import DEFAULT_HOST, ServerProcess, start_server
from kalibrot_pin.viewer._style import RGBA, _hex, _import_meshcat


@dataclass
class _Command:
    kind: str
    path: str
    data: bytes


def _pack(command: dict[str, Any]) -> _Command:
    import umsgpack

    return _Command(command["type"], command["path"], umsgpack.packb(command))


_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; font-family: sans-serif; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#kalibrot-legend {{ position: absolute; left: 10px; top: 10px; background: rgba(255,255,255,0.85);
  padding: 6px 10px; border-radius: 4px; font-size: 13px; line-height: 1.5; }}
#kalibrot-legend span {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px;
  vertical-align: middle; border: 1px solid #555; }}
#kalibrot-legend .note {{ font-size: 12px; color: #444; max-width: 420px; }}
#kalibrot-show button {{ font-size: 13px; margin: 2px 2px 0 0; }}
#kalibrot-show button.on {{ font-weight: bold; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="kalibrot-legend"><b>{title}</b><br>{legend}{notes}{toggle}</div>
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var kalibrotCommands = [
{commands}
];
kalibrotCommands.forEach(function (b64) {{
  var raw = atob(b64);
  var bytes = new Uint8Array(raw.length);
  for (var i = 0; i < raw.length; i++) {{ bytes[i] = raw.charCodeAt(i); }}
  viewer.handle_command_bytearray(bytes);
}});
document.body.setAttribute("data-kalibrot-commands", String(kalibrotCommands.length));
function kalibrotShow(which) {{
  ["nominal", "calibrated"].forEach(function (robot) {{
    viewer.set_property(["meshcat", robot], "visible", which === "both" || which === robot);
  }});
  document.querySelectorAll("#kalibrot-show button").forEach(function (b) {{
    b.className = b.getAttribute("data-show") === which ? "on" : "";
  }});
  document.body.setAttribute("data-kalibrot-show", which);
}}
if (document.getElementById("kalibrot-show")) {{
  var kalibrotStart = window.location.hash.replace("#", "");
  kalibrotShow(["nominal", "calibrated"].indexOf(kalibrotStart) >= 0 ? kalibrotStart : "both");
}}
</script>
</body>
</html>
"""


@dataclass
class CalibrationScene:
    """A recorded meshcat scene: replay it into a live viewer or write it as a static page.

    Build it with :func:`show_calibration`. ``commands`` are the meshcat commands in order
    (msgpack-encoded as the meshcat server stores them); ``legend`` maps labels to RGBA
    colours for the page's legend; ``n_frames`` is the number of configurations shown;
    ``configurations`` maps each robot's root (``nominal``, ``calibrated``) to the joint
    values (n_frames, n) it is drawn at [rad, m] (None: its zero configuration); ``notes``
    are the legend's sentences under its entries (what was subsampled); ``drawn`` is
    (configurations drawn, of how many) when the points are a subsample; ``error_scale`` is
    the factor the error segments are drawn longer by.
    """

    commands: list[_Command]
    legend: dict[str, RGBA]
    n_frames: int
    title: str = "kalibrot-pin calibration"
    configurations: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    drawn: tuple[int, int] | None = None
    error_scale: float = 1.0

    def html(self) -> str:
        """A self-contained HTML page (three.js and meshes inlined; works offline)."""
        from meshcat.servers.zmqserver import VIEWER_ROOT

        mainjs = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
        commands = ",\n".join(
            '"' + base64.b64encode(c.data).decode("ascii") + '"' for c in self.commands
        )
        legend = "<br>".join(
            f'<span style="background:#{_hex(rgba):06x};opacity:{max(rgba[3], 0.5):.2f}">'
            f"</span>{html_lib.escape(label)}"
            for label, rgba in self.legend.items()
        )
        notes = "".join(f'<div class="note">{html_lib.escape(n)}</div>' for n in self.notes)
        return _HTML.format(
            title=html_lib.escape(self.title), legend=legend, notes=notes, toggle=self._toggle(),
            mainjs=mainjs, commands=commands,
        )  # fmt: skip

    def _toggle(self) -> str:
        """Buttons that show both robots or one of them (when there are two).

        ``#nominal`` or ``#calibrated`` at the end of the page's address starts with one.
        """
        if not {"nominal", "calibrated"} <= set(self.configurations):
            return ""
        buttons = "".join(
            f'<button type="button" data-show="{w}" onclick="kalibrotShow(\'{w}\')">{w}</button>'
            for w in ("both", "nominal", "calibrated")
        )
        return f'<div id="kalibrot-show">show: {buttons}</div>'

    def write_html(
        self,
        path: str | os.PathLike[str],
        *,
        force: bool = False,
        transaction: OutputTransaction | None = None,
    ) -> Path:
        """Write :meth:`html` atomically to ``path`` (refuses to overwrite unless ``force``).

        Args:
            path: Output file (its folder is created when missing).
            force: Replace an existing file.
            transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
                (committed by its owner with the other outputs) instead of on its own.

        Raises:
            OutputError: The file exists (without ``force``), is being written by another
                run, or cannot be written.
        """
        with joined(transaction) as tx:
            tx.ensure_file(path, force=force, parents=True)
            tx.reserve()
            tx.write_text(path, self.html())
        return Path(path)

    def replay(self, visualizer: Any) -> None:
        """Send every command to a connected ``meshcat.Visualizer`` (its window's zmq socket)."""
        sock = visualizer.window.zmq_socket
        for c in self.commands:
            sock.send_multipart([c.kind.encode("utf-8"), c.path.encode("utf-8"), c.data])
            sock.recv()

    def serve(
        self,
        *,
        open: bool = False,  # noqa: A002
        zmq_url: str | None = None,
        host: str = DEFAULT_HOST,
        port: int | None = None,
    ) -> LiveViewer:
        """Start a meshcat server (or connect to ``zmq_url``) and show the scene there.

        The server's web page listens on ``host`` only (loopback by default: meshcat's own
        server listens on every interface) and the server exits with this process, even
        when it is killed (SIGKILL, SIGHUP).

        Args:
            open: Open the page in the default web browser (False: only return the URL).
            zmq_url: Connect to a running ``meshcat-server`` instead of starting one.
            host: Address of the web server: ``127.0.0.1`` (default), ``localhost``, an
                address of this machine, or ``0.0.0.0`` / ``::`` for every interface
                (anyone who can reach the machine sees the scene).
            port: Web port (default: the first free one from 7000).

        Returns:
            A :class:`LiveViewer` (``.url``; call ``.close()`` or use it as a context manager).

        Raises:
            OSError: The server cannot listen on ``host`` / ``port``, or did not start.
        """
        meshcat = _import_meshcat()
        server = None if zmq_url is not None else start_server(host, port)
        try:
            # meshcat prints the URL, and drops (unclosed) its first zmq socket when it
            # connects to a running server: neither is for our users
            with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
                warnings.simplefilter("ignore", ResourceWarning)
                vis = meshcat.Visualizer(zmq_url=zmq_url if server is None else server.zmq_url)
                gc.collect()  # the dropped socket's warning comes when it is collected
        except BaseException:
            if server is not None:
                server.stop()
            raise
        url = str(vis.url()) if server is None else server.web_url
        viewer = LiveViewer(visualizer=vis, url=url, server=server)
        try:
            self.replay(vis)
        except BaseException:
            viewer.close()
            raise
        if open:
            vis.open()
        return viewer


@dataclass
class LiveViewer:
    """A running meshcat viewer: ``url`` to open in a browser, ``close()`` to stop the server.

    Attributes:
        visualizer: The connected ``meshcat.Visualizer``.
        url: The page's URL.
        server: The server child this process started (None when connected to another
            one through ``zmq_url``); ``server.process`` is its ``subprocess.Popen``.
    """

    visualizer: Any
    url: str
    server: ServerProcess | None = None

    def close(self) -> None:
        """Close the zmq socket and stop the server subprocess this process started (if any)."""
        window = self.visualizer.window
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        if self.server is not None:
            self.server.stop()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
