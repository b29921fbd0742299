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
    from cprpn.serve.supervisor import MAX_PROCESSES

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
    p.add_argument("--store", default=None, metavar="DIR",
                   help="folder uploaded maps persist in, shared by every process given it "
                        "(default $CPRPN_STORE or ~/.local/share/cprpn/maps)")
    p.add_argument("--store-bytes", type=int, default=None, metavar="N",
                   help="size cap of the store; least recently used uploads go first (default 2 GiB)")
    p.add_argument("--no-store", action="store_true", help="keep uploads in memory only")
    p.add_argument("--batch-window", type=float, default=0.0, metavar="MS",
                   help="batch concurrent requests' network forwards that arrive within MS milliseconds "
                        "(default 0: off; measured in docs/services.md)")
    p.add_argument("--max-batch", type=int, default=8, metavar="N", help="largest batch (default 8)")
    p.add_argument("--processes", type=int, default=1, metavar="N",
                   help="service processes sharing the port and the store, kept alive by a supervisor "
                        "that passes SIGINT/SIGTERM on (default 1: this process serves; at most "
                        f"{MAX_PROCESSES}; more than the cores, here {default_workers()}, is warned about)")
    p.add_argument("--socket-fd", type=int, default=None, metavar="FD",
                   help="serve on this inherited listening socket (how --processes starts its replicas)")
    p.add_argument("--supervisor-pid", type=int, default=None, metavar="PID",
                   help="stop when process PID ends, however it ends (how --processes ties its "
                        "replicas to the supervisor)")
    from cprpn.serve.ray_serve import DEFAULT_REPLICA_CPUS, DEFAULT_TARGET_ONGOING

    ray = p.add_argument_group("Ray Serve (the [ray] extra; docs/services.md)")
    ray.add_argument("--ray", action="store_true",
                     help="serve as a Ray Serve deployment: a local Ray cluster on 127.0.0.1 with the "
                          "dashboard off, or the cluster at --ray-address")
    ray.add_argument("--ray-address", default=None, metavar="ADDR",
                     help="join this running Ray cluster (e.g. auto, or HEAD:6379) instead of starting one")
    ray.add_argument("--replicas", default=None, metavar="N|MIN:MAX",
                     help="a fixed number of replicas, or autoscaling bounds (default 1)")
    ray.add_argument("--replica-cpus", type=float, default=DEFAULT_REPLICA_CPUS, metavar="C",
                     help=f"Ray CPUs per replica; its default --workers (default {DEFAULT_REPLICA_CPUS:g})")
    ray.add_argument("--target-ongoing", type=float, default=DEFAULT_TARGET_ONGOING, metavar="R",
                     help=f"autoscaling aims at R requests in flight per replica (default {DEFAULT_TARGET_ONGOING:g})")
    p.set_defaults(func=run)


def store_options(args: argparse.Namespace) -> dict:
    """create_app's store_dir / store_bytes from --store / --store-bytes / --no-store; the folder
    is created and checked here, before any replica or network starts (one line when it cannot
    be: a file, a parent that is a file, no permission)."""
    from cprpn.serve.mapdir import DEFAULT_STORE_BYTES, default_store_dir, writable_folder

    if args.no_store:
        if args.store is not None:
            raise ConfigError("--store and --no-store exclude each other")
        return {"store_dir": None}
    size = DEFAULT_STORE_BYTES if args.store_bytes is None else args.store_bytes
    if size < 1:
        raise ConfigError(f"--store-bytes must be a positive number of bytes, got {size}")
    folder = args.store if args.store is not None else default_store_dir()
    try:
        writable_folder(folder)
    except OSError as e:
        raise ConfigError(f"--store must be a writable folder: {folder} ({e.strerror or e})") from None
    return {"store_dir": folder, "store_bytes": size}


def check_processes(n: int) -> None:
    """--processes is 1..MAX_PROCESSES (ConfigError); more than the cores plans no faster (the
    work is CPU-bound) and costs a network's memory each: a warning on stderr."""
    from cprpn.serve.limits import default_workers
    from cprpn.serve.supervisor import MAX_PROCESSES

    if not 1 <= n <= MAX_PROCESSES:
        raise ConfigError(f"--processes must be in 1..{MAX_PROCESSES}, got {n}")
    cores = default_workers()
    if n > cores:
        print(f"cprpn serve: warning: --processes {n} is more than the {cores} cores this process may "
              f"use: replicas beyond one per core add memory, not throughput", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    if args.supervisor_pid is not None:  # a replica: first of all, stop when the supervisor ends
        from cprpn.serve.supervisor import follow_supervisor

        follow_supervisor(args.supervisor_pid)
    try:
        import uvicorn

        from cprpn.serve import Limits, create_app
    except ImportError as e:
        raise ConfigError(f"cprpn serve needs the [serve] extra ({e.name} is missing): "
                          f"pip install 'cprpn[serve]'") from None
    from cprpn.serve.signals import (STOP_GRACE_S, Interrupted, StopSignals, exit_now, leave_if_busy,
                                     wait_until)

    if not 0 < args.port < 65536:
        raise ConfigError(f"--port must be in 1..65535, got {args.port}")
    options = {"max_upload_bytes": args.max_upload_bytes, "max_map_pixels": args.max_map_pixels,
               "request_timeout_s": args.request_timeout, "max_pending": args.max_pending}
    if args.workers is not None:
        options["workers"] = args.workers
    limits = Limits(**options)
    store = store_options(args)
    if not (args.batch_window >= 0) or args.max_batch < 1:
        raise ConfigError(f"--batch-window must be >= 0 ms and --max-batch >= 1, got {args.batch_window:g}, "
                          f"{args.max_batch}")
    check_processes(args.processes)
    if args.ray:
        if args.processes > 1 or args.socket_fd is not None:
            raise ConfigError("--ray runs replicas itself (--replicas): not with --processes or --socket-fd")
        return run_ray(args, limits, store)
    if args.ray_address is not None or args.replicas is not None:
        raise ConfigError("--ray-address and --replicas need --ray")
    if args.processes > 1 and args.socket_fd is None:
        from cprpn.serve.supervisor import supervise

        sock = listen_socket(args.host, args.port)
        print(f"cprpn serve: http://{_url_host(args.host)}:{args.port}/  ({args.processes} processes x "
              f"{limits.workers} workers)", flush=True)
        try:
            return supervise(sock, args.processes, replica_args(args, store),
                             say=lambda text: print(text, file=sys.stderr, flush=True))
        finally:
            sock.close()
    svc = None
    with StopSignals() as stop:  # Interrupted during start-up
        # before the network loads: fail fast
        sock = listen_socket(args.host, args.port) if args.socket_fd is None else inherited_socket(args.socket_fd)
        try:
            app = create_app(limits, maps_dir=None if args.no_maps else args.maps_dir, warm=True, **store,
                             batch_window_s=args.batch_window / 1e3, max_batch=args.max_batch)
            svc = app.state.service
            if stop.signum is not None:  # a stop during start-up that a library's handler swallowed
                raise Interrupted(stop.signum)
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
        exit_now(stop.exit_code)
    return stop.exit_code


def run_ray(args: argparse.Namespace, limits, store: dict) -> int:
    """``cprpn serve --ray``: deploy the service on Ray Serve and wait for SIGINT/SIGTERM."""
    import dataclasses
    import math
    import time

    from cprpn.serve import ray_serve
    from cprpn.serve.signals import Interrupted, StopSignals

    if not args.replica_cpus > 0 or not args.target_ongoing > 0:
        raise ConfigError(f"--replica-cpus and --target-ongoing must be positive, got "
                          f"{args.replica_cpus:g}, {args.target_ongoing:g}")
    replica_set = ray_serve.ReplicaSet(ray_serve.parse_replicas(args.replicas or "1"), args.replica_cpus,
                                       args.target_ongoing)
    if args.workers is None:  # a replica plans on the CPUs Ray reserved for it
        limits = dataclasses.replace(limits, workers=max(1, math.ceil(args.replica_cpus)))
    listen_socket(args.host, args.port).close()  # fail fast: a bad address or a port in use
    app_options = {"limits": limits, "maps_dir": None if args.no_maps else args.maps_dir, **store,
                   "batch_window_s": args.batch_window / 1e3, "max_batch": args.max_batch}
    lo, hi = replica_set.replicas
    with StopSignals() as stop:
        try:
            logs = ray_serve.start(args.ray_address, args.host, args.port, limits.request_timeout_s)
            stop.reclaim()  # ray.init installs its own SIGTERM handler
            ray_serve.deploy(app_options, replica_set)
            print(f"cprpn serve: http://{_url_host(args.host)}:{args.port}/  (Ray Serve: "
                  f"{lo if lo == hi else f'{lo} to {hi}'} replicas x {limits.workers} workers; "
                  f"Ray logs in {logs})", flush=True)
            stop.serving()
            while stop.signum is None:
                time.sleep(0.2)
        except Interrupted:
            pass
        finally:
            ray_serve.shutdown(own_cluster=args.ray_address is None)
    if stop.signum is not None:
        print(f"cprpn serve: stopped ({stop.name})", file=sys.stderr, flush=True)
    return stop.exit_code


def replica_args(args: argparse.Namespace, store: dict) -> list[str]:
    """The ``cprpn serve`` options a replica of ``--processes`` gets: this command's, resolved."""
    out = ["--host", args.host, "--port", str(args.port), "--max-upload-bytes", str(args.max_upload_bytes),
           "--max-map-pixels", str(args.max_map_pixels), "--request-timeout", repr(args.request_timeout)]
    if args.workers is not None:
        out += ["--workers", str(args.workers)]
    if args.max_pending is not None:
        out += ["--max-pending", str(args.max_pending)]
    out += ["--no-maps"] if args.no_maps else ["--maps-dir", str(args.maps_dir)]
    out += ["--batch-window", repr(args.batch_window), "--max-batch", str(args.max_batch)]
    if store["store_dir"] is None:
        out += ["--no-store"]
    else:
        out += ["--store", str(store["store_dir"]), "--store-bytes", str(store["store_bytes"])]
    return out


def inherited_socket(fd: int) -> socket.socket:
    """The listening socket a supervisor passed down as file descriptor ``fd``."""
    try:
        return socket.socket(fileno=fd)
    except OSError as e:
        raise ConfigError(f"--socket-fd {fd}: not an open socket ({e.strerror})") from None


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
