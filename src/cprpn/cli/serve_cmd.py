"""``cprpn serve``: the HTTP planning service and browser viewer (needs the ``[serve]`` extra)."""
from __future__ import annotations

import argparse
import ipaddress
import re
import socket
import sys

from cprpn.errors import ConfigError

DEFAULT_HOST = "127.0.0.1"  # loopback: expose it on purpose (--host 0.0.0.0), never by default
DEFAULT_PORT = 8000


def register(sub: argparse._SubParsersAction) -> None:
    from cprpn.serve.limits import (
        DEFAULT_MAX_MAP_PIXELS,
        DEFAULT_MAX_UPLOAD_BYTES,
        DEFAULT_REQUEST_TIMEOUT_S,
        default_workers,
    )

    p = sub.add_parser(
        "serve", help="run the HTTP planning service with its browser viewer",
        description="Serve the planners over HTTP (FastAPI + uvicorn): the viewer at /, the API "
                    "under /v1 (maps, plan), OpenAPI at /openapi.json. The shared real maps are "
                    "preloaded; the default planner (the network) is loaded once at start. "
                    "SIGINT (Ctrl-C) and SIGTERM stop it within a few seconds (requests still "
                    "running after 1 s are abandoned). Exit status 130 after SIGINT, 143 after "
                    "SIGTERM (128 + the signal), 1 when the [serve] extra is missing, an option is "
                    "bad or the address cannot be listened on (one line).")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to bind (default {DEFAULT_HOST})")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})")
    p.add_argument("--workers", type=int, default=None,
                   help=f"planning threads (default: one per core, here {default_workers()})")
    p.add_argument("--max-pending", type=int, default=None,
                   help="requests admitted at once before 503 + Retry-After (default 8 per worker)")
    p.add_argument("--max-upload-bytes", type=int, default=DEFAULT_MAX_UPLOAD_BYTES,
                   help=f"largest request body (default {DEFAULT_MAX_UPLOAD_BYTES})")
    p.add_argument("--max-map-pixels", type=int, default=DEFAULT_MAX_MAP_PIXELS,
                   help=f"largest map, width x height (default {DEFAULT_MAX_MAP_PIXELS})")
    p.add_argument("--request-timeout", type=float, default=DEFAULT_REQUEST_TIMEOUT_S,
                   help=f"seconds a request may take, queueing included (default "
                        f"{DEFAULT_REQUEST_TIMEOUT_S:g}); then 503")
    p.add_argument("--maps-dir", default="shared",
                   help="folder of map folders to preload (default: the shared real maps)")
    p.add_argument("--no-maps", action="store_true", help="preload no maps (uploads only)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        import uvicorn

        from cprpn.serve import Limits, create_app
    except ImportError as e:
        raise ConfigError(f"cprpn serve needs the [serve] extra ({e.name} is missing): "
                          f"pip install 'cprpn[serve]'") from None
    from cprpn.serve.signals import STOP_GRACE_S, Interrupted, StopSignals, leave_if_busy, wait_until

    if not 0 < args.port < 65536:
        raise ConfigError(f"--port must be in 1..65535, got {args.port}")
    options = {"max_upload_bytes": args.max_upload_bytes, "max_map_pixels": args.max_map_pixels,
               "request_timeout_s": args.request_timeout, "max_pending": args.max_pending}
    if args.workers is not None:
        options["workers"] = args.workers
    limits = Limits(**options)
    svc = None
    with StopSignals() as stop:  # Interrupted during start-up
        sock = listen_socket(args.host, args.port)  # before the network loads: fail fast
        try:
            app = create_app(limits, maps_dir=None if args.no_maps else args.maps_dir, warm=True)
            svc = app.state.service
            print(f"cprpn serve: http://{_url_host(args.host)}:{args.port}/  ({limits.workers} "
                  f"workers, {len(svc.store.list())} maps, default planner {svc.default_planner})",
                  flush=True)
            server = uvicorn.Server(uvicorn.Config(app, log_level="info",
                                                   timeout_graceful_shutdown=STOP_GRACE_S))
            # a signal before uvicorn takes them over stops it at once; while it runs, uvicorn
            # shuts down gracefully and hands the signal back (recorded here)
            stop.serving(wake=lambda: setattr(server, "should_exit", True))
            server.run(sockets=[sock])
        except Interrupted:
            pass
        finally:
            stop.serving()
            sock.close()
    if stop.signum is not None:
        print(f"cprpn serve: stopped ({stop.name})", file=sys.stderr, flush=True)
        if svc is not None:
            leave_if_busy(lambda t: wait_until(lambda: svc.gate.in_use == 0, t), stop.exit_code,
                          lambda text: print(f"cprpn serve: {text}", file=sys.stderr))
    return stop.exit_code


def listen_socket(host: str, port: int) -> socket.socket:
    """A socket bound to ``host``:``port`` (uvicorn listens on it), or ConfigError in one line:
    a malformed address, a name that does not resolve, an address not on this machine, a port
    in use. ``999.1.1.1`` is refused as a malformed IPv4 address, without a DNS lookup."""
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise ConfigError(f"--host {host!r} is not an IPv4 address") from None
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as e:
        raise ConfigError(f"--host {host!r}: {e.strerror}") from None
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
    except OSError as e:
        sock.close()
        raise ConfigError(f"cannot listen on {host} port {port}: {e.strerror}") from None
    sock.set_inheritable(True)
    return sock


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host
