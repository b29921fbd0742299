"""``cprpn serve``: the HTTP planning service and browser viewer (needs the ``[serve]`` extra)."""
from __future__ import annotations

import argparse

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
                    "Exit status 1 when the [serve] extra is missing or an option is bad.")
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
    if not 0 < args.port < 65536:
        raise ConfigError(f"--port must be in 1..65535, got {args.port}")
    options = {"max_upload_bytes": args.max_upload_bytes, "max_map_pixels": args.max_map_pixels,
               "request_timeout_s": args.request_timeout, "max_pending": args.max_pending}
    if args.workers is not None:
        options["workers"] = args.workers
    limits = Limits(**options)
    app = create_app(limits, maps_dir=None if args.no_maps else args.maps_dir, warm=True)
    svc = app.state.service
    print(f"cprpn serve: http://{args.host}:{args.port}/  ({limits.workers} workers, "
          f"{len(svc.store.list())} maps, default planner {svc.default_planner})", flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="info")
    return 0
