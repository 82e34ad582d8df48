"""The rerun stream a run is watched through: an .rrd file, a native viewer, or rerun's web
viewer served from this process; ``require_rerun`` names the extra when rerun is missing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from opal_explore.config import ViewConfig
from opal_explore.errors import OpalInputError

APP_ID = "opal_explore"
INSTALL_HINT = "watching a run needs rerun: pip install 'opal-explore[viz]'"


def require_rerun():
    """The rerun module, or OpalInputError naming the extra to install."""
    try:
        import rerun as rr
    except ImportError as exc:
        raise OpalInputError(INSTALL_HINT) from exc
    if rr is None:  # sys.modules['rerun'] = None
        raise OpalInputError(INSTALL_HINT)
    return rr


def open_stream(*, rrd: str | Path | None = None, live: bool = False, web: bool = False,
                web_port: int = ViewConfig.web_port, grpc_port: int = ViewConfig.grpc_port, name: str | None = None):
    """A new ``rr.RecordingStream`` (never the global one) sending to an .rrd file, a spawned or
    running viewer on ``grpc_port`` (``live``), and/or rerun's web viewer served from here
    (``web``: a gRPC server on ``grpc_port``, the viewer's page on ``web_port``)."""
    rr = require_rerun()
    rec = rr.RecordingStream(APP_ID)
    if name:
        rec.send_recording_name(name)
    sinks: list[Any] = []
    if rrd is not None:
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd)))
    if web:  # a gRPC server here, and rerun's web viewer (served here too) reading from it
        server = rr.GrpcServerSink(port=grpc_port)
        sinks.append(server)
        rec.set_sinks(*sinks)
        rr.serve_web_viewer(connect_to=server.uri, open_browser=False, web_port=web_port)
        return rec
    if live:
        rr.spawn(port=grpc_port, connect=False)  # starts a viewer unless one listens there already
        sinks.append(rr.GrpcSink(url=f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
    if sinks:
        rec.set_sinks(*sinks)
    return rec


def web_viewer_url(web_port: int = ViewConfig.web_port, grpc_port: int = ViewConfig.grpc_port) -> str:
    """The address to open: rerun's web viewer here, told where the recording streams from."""
    from urllib.parse import quote

    return f"http://localhost:{web_port}/?url=" + quote(f"rerun+http://localhost:{grpc_port}/proxy", safe="")
