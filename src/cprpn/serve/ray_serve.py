"""``cprpn serve --ray``: the same planning service as a Ray Serve deployment (the ``[ray]`` extra).

Why Ray Serve: beyond one machine a fleet needs replicas placed on whatever nodes have cores,
started and stopped with the load; Ray Serve does that (a controller that restarts failed
replicas, an HTTP proxy per node routing to the least-loaded replica, autoscaling between bounds)
and has its own request batching. Each replica runs the app of :func:`cprpn.serve.app.create_app`
unchanged (routes, limits, errors, viewer), built inside the replica so the network loads there;
uploads persist in the content-addressed store folder (:mod:`cprpn.serve.mapdir`), which must be
storage every replica reaches (one machine: a local folder; a cluster: a shared mount at the same
path on every node). With a batch window, concurrent requests' network forwards in one replica go
through ``ray.serve.batch`` (:class:`ServeBatcher`) instead of cprpn's own batcher.

A cluster this command starts is local and bound to loopback (the head's address is 127.0.0.1),
with the dashboard off: the dashboard's job API runs code for whoever reaches it. Ray itself is
imported only here, inside functions: the rest of cprpn never needs it.
"""
from __future__ import annotations

import asyncio
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cprpn.errors import ConfigError
from cprpn.serve.signals import STOP_GRACE_S

APP_NAME = "cprpn"               # the Serve application (and deployment) name
LOOPBACK = "127.0.0.1"
LOOPBACK_NODE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray keeps 127.0.0.1 as the node address
DEFAULT_REPLICA_CPUS = 1.0       # Ray CPUs each replica reserves (and its torch threads)
DEFAULT_TARGET_ONGOING = 2.0     # autoscaling: requests in flight per replica it aims for


def parse_replicas(text: str) -> tuple[int, int]:
    """``"N"`` (a fixed count) or ``"MIN:MAX"`` (autoscaling bounds), 1 <= MIN <= MAX."""
    parts = str(text).split(":")
    try:
        lo, hi = (int(parts[0]), int(parts[-1])) if len(parts) <= 2 else (0, -1)
    except ValueError:
        lo, hi = 0, -1
    if not 1 <= lo <= hi:
        raise ConfigError(f"--replicas must be N or MIN:MAX with 1 <= MIN <= MAX, got {text!r}")
    return lo, hi


@dataclass(frozen=True)
class ReplicaSet:
    """How many replicas, what each reserves, and how they scale."""

    replicas: tuple[int, int] = (1, 1)               # (min, max); equal: a fixed count
    cpus: float = DEFAULT_REPLICA_CPUS
    target_ongoing: float = DEFAULT_TARGET_ONGOING

    def deployment_options(self, max_ongoing: int) -> dict:
        """``serve.deployment`` options: a fixed count or autoscaling bounds. Each replica takes
        as many requests at once as its own gate admits (``max_ongoing``); beyond that the proxy
        holds as many again per replica, then answers 503 (Ray Serve's back-pressure), so the
        wait stays bounded as with ``--processes``."""
        lo, hi = self.replicas
        opts: dict = {"name": APP_NAME, "ray_actor_options": {"num_cpus": self.cpus},
                      "max_ongoing_requests": max_ongoing, "max_queued_requests": max_ongoing * hi,
                      # a stop abandons requests after STOP_GRACE_S, as with --processes (Ray's
                      # defaults, 20 s and a 2 s poll, kept a stop waiting half a minute)
                      "graceful_shutdown_timeout_s": STOP_GRACE_S,
                      "graceful_shutdown_wait_loop_s": min(STOP_GRACE_S, 0.25)}
        if lo == hi:
            opts["num_replicas"] = lo
        else:
            opts["autoscaling_config"] = {"min_replicas": lo, "max_replicas": hi, "initial_replicas": lo,
                                          "target_ongoing_requests": self.target_ongoing}
        return opts


class ServeBatcher:
    """:class:`cprpn.planning.batching.ForwardBatcher`'s interface on ``ray.serve.batch``.

    The planners run on the service's worker threads; a forward is handed to the replica's event
    loop (``loop``), where Ray Serve collects the calls of one window (at most ``max_batch``),
    and the batch runs on a thread so the loop keeps accepting requests. Inputs of different
    shapes in one batch are run as one forward per shape.
    """

    def __init__(self, run: Callable[[np.ndarray], np.ndarray], window_s: float, max_batch: int,
                 loop: asyncio.AbstractEventLoop) -> None:
        from ray import serve

        self.run, self.loop = run, loop
        self._local = threading.local()

        @serve.batch(max_batch_size=int(max_batch), batch_wait_timeout_s=float(window_s))
        async def batched(items: list[tuple[np.ndarray, float]]) -> list[tuple[np.ndarray, int, float]]:
            started = time.perf_counter()
            outs = await asyncio.to_thread(self._run_by_shape, [x for x, _ in items])
            return [(y, n, max(0.0, started - t0)) for (y, n), (_, t0) in zip(outs, items)]

        self._batched = batched

    def _run_by_shape(self, xs: list[np.ndarray]) -> list[tuple[np.ndarray, int]]:
        groups: dict[tuple, list[int]] = {}
        for i, x in enumerate(xs):
            groups.setdefault((x.shape, x.dtype.str), []).append(i)
        out: list = [None] * len(xs)
        for members in groups.values():
            ys = self.run(np.stack([xs[i] for i in members]))
            for j, i in enumerate(members):
                out[i] = (ys[j], len(members))
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        future = asyncio.run_coroutine_threadsafe(self._batched((x, time.perf_counter())), self.loop)
        y, size, wait_s = future.result()
        self._local.last = {"size": size, "wait_s": wait_s}
        return y

    def last(self) -> dict:
        """The calling thread's last batch: {"size": n, "wait_s": seconds before its forward}."""
        return dict(getattr(self._local, "last", {"size": 0, "wait_s": 0.0}))


class PlanningReplica:
    """One replica: builds :func:`create_app` with ``app_options`` on the replica, its network
    loaded before the replica reports ready, batching through :class:`ServeBatcher`."""

    def __init__(self, app_options: dict) -> None:
        self.app_options = app_options

    async def __serve_build_asgi_app__(self):
        from functools import partial

        from cprpn.serve.app import create_app

        loop = asyncio.get_running_loop()
        build = partial(create_app, **self.app_options, warm=True,
                        batcher=partial(ServeBatcher, loop=loop))
        # built on a thread: the warm-up's forwards go through ServeBatcher, which waits on
        # this loop (building on the loop itself deadlocked with a batch window)
        return await loop.run_in_executor(None, build)


def build_application(app_options: dict, replica_set: ReplicaSet):
    """The bound Serve application of :class:`PlanningReplica` (``serve.run`` deploys it)."""
    from ray import serve

    limits = app_options["limits"]
    deployment = serve.deployment(serve.ingress()(PlanningReplica),
                                  **replica_set.deployment_options(limits.pending))
    return deployment.bind(app_options)


def start(address: str | None, host: str, port: int, request_timeout_s: float,
          num_cpus: int | None = None) -> str:
    """Connect to the cluster at ``address``, or (None) start a local one bound to loopback with
    the dashboard off, and start Serve's HTTP proxy on ``host``:``port``; returns where the
    cluster's logs are. ConfigError in one line when Ray is missing or will not start."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report to anyone
    os.environ.setdefault("RAY_AUTH_MODE", "token")  # every Ray RPC needs the cluster's token
    if address is None:
        # Ray turns a node address of 127.0.0.1 into the machine's reachable one, and then its
        # servers (GCS, raylet, workers, agents) listen on every interface; with this switch off
        # it keeps loopback, and every one of them binds 127.0.0.1 (tests/serve/test_serve_ray.py
        # checks each listening socket). Read by Ray at import: set before it.
        os.environ[LOOPBACK_NODE_ENV] = "0"
    try:
        import ray
        from ray import serve
    except ImportError as e:
        raise ConfigError(f"cprpn serve --ray needs the [ray] extra ({e.name} is missing): "
                          f"pip install 'cprpn[ray]'") from None
    try:
        if address is None:
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                     _node_ip_address=LOOPBACK, log_to_driver=False, configure_logging=False)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        serve.start(http_options={"host": host, "port": port, "request_timeout_s": request_timeout_s + 5},
                    logging_config={"log_level": "WARNING"})
    except (ConnectionError, RuntimeError, ValueError) as e:
        shutdown(own_cluster=address is None)
        raise ConfigError(f"cprpn serve --ray: Ray did not start: {str(e).splitlines()[0]}") from None
    # Ray's default temporary folder (ray.init's _temp_dir); a cluster started elsewhere keeps its own
    return "/tmp/ray/session_latest/logs" if address is None else "the cluster's session folder"


def deploy(app_options: dict, replica_set: ReplicaSet) -> None:
    """Deploy (or update) the application at ``/``; returns once every replica is ready."""
    from ray import serve

    serve.run(build_application(app_options, replica_set), name=APP_NAME, route_prefix="/",
              blocking=False)


def shutdown(own_cluster: bool = True) -> None:
    """Leave the cluster: a local cluster started by :func:`start` is stopped with everything in
    it (its raylet ends every worker: Serve's own graceful shutdown waited on its controller for
    30 s and more, the actors running meanwhile); on a joined one delete only this application,
    leaving Serve and whatever else runs there to its operator."""
    try:
        import ray
        from ray import serve
    except ImportError:
        return
    if ray.is_initialized():
        try:
            if not own_cluster:
                serve.delete(APP_NAME)
        finally:
            ray.shutdown()
