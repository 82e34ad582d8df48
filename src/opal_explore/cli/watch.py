"""Watching a run in rerun from the command line: the --live/--web/--rrd flags, the stream they
ask for, and keeping a served web viewer up (``opal explore``, ``opal replay``)."""

from __future__ import annotations

import argparse
import os
import sys
import time

from opal_explore.cli.common import say
from opal_explore.config import ViewConfig
from opal_explore.errors import OpalInputError


def add_watch_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", action="store_true", help="watch in rerun: open or join a viewer (extra [viz])")
    p.add_argument("--web", action="store_true",
                   help="with --live: serve rerun's web viewer (http://localhost:PORT) instead of a native one")
    p.add_argument("--web-port", type=int, default=ViewConfig.web_port, help="web viewer port (default: %(default)s)")
    p.add_argument("--grpc-port", type=int, default=ViewConfig.grpc_port,
                   help="port of the viewer (--live) or of the recording's server (--web) (default: %(default)s)")
    p.add_argument("--rrd", default=None, metavar="FILE", help="save a rerun recording (.rrd) (extra [viz])")


def open_watch(args: argparse.Namespace, name: str):
    """The rerun stream the flags ask for, or None; fails at once when rerun is missing."""
    if not (args.live or args.web or args.rrd):
        return None
    from opal_explore.viz.rerun_log import open_stream, web_viewer_url

    if args.log_every < 1:
        raise OpalInputError(f"--log-every {args.log_every}: must be 1 or more")
    for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if not 0 < port < 65536:
            raise OpalInputError(f"{flag} {port}: not a port (1-65535)")
    if (args.live and not args.web and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        say("no display for rerun's viewer here: --live --web serves the web viewer instead")
    rec = open_stream(rrd=args.rrd, live=args.live, web=args.web, web_port=args.web_port,
                      grpc_port=args.grpc_port, name=name)
    if args.web:
        say(f"rerun web viewer: open {web_viewer_url(args.web_port, args.grpc_port)} (Ctrl-C to stop)")
    return rec


def wait_web(args: argparse.Namespace, rec) -> None:
    """The web viewer is served from this process: keep it up until Ctrl-C, then leave at once.
    (rerun's shutdown at exit waits for the viewers connected to its gRPC server and would hang
    here; the run folder is written, an --rrd is flushed, the served recording lives in memory.)"""
    if args.web:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            rec.flush()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)
