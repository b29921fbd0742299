"""A fleet of simulated robots against ``cprpn serve`` (issue 22): throughput, latency, errors.

K robots share one real map; each asks for a plan at a fixed rate for a fixed time (open loop:
a robot sends its next request on schedule even when the last is slow, as a fleet re-planning
once a second does; a late answer is still counted, with its latency). Loopback only, bounded in
count and time. Per configuration (processes x workers, batching) it prints requests answered,
throughput, p50/p99 latency, errors, 503s and the client's own CPU share; every answered path is
checked client-side (start, goal, collision-free on the inflated map), so "none wrong" is
measured, not assumed. Fault runs, on a 2-process service:

- ``kill``: SIGKILL one replica half way (clients retry a failed request once);
- ``restart``: SIGTERM the whole service half way and start it again on the same store;
- ``corrupt``: a garbage file in the store beside a real upload; the upload stays served.

    python benchmarks/fleet_load.py --robots 40 --rate 1 --duration 60 --configs 1x1 2x1 2x1b
    python benchmarks/fleet_load.py --robots 40 --rate 1 --duration 60 --fault kill restart corrupt
    python benchmarks/fleet_load.py --closed 8 --duration 30 --configs 1x1 2x1   # throughput at saturation
    python benchmarks/fleet_load.py --configs 2x1 --planner astar --map movingai-dev-TheFrozenSea

``--map`` is any shared map's service id (``GET /v1/maps``; default ros-tb3_sandbox), ``--planner``
any planner (default cprpn).

A configuration ``PxW`` is --processes P --workers W; a trailing ``b`` adds --batch-window 5,
``pN`` --max-pending N; a leading ``r`` serves on Ray Serve instead (``cprpn serve --ray
--replicas P``, a local cluster on loopback; the [ray] extra), e.g. ``r2x1``, ``r2x2b``, and
``r1-2x1`` autoscales between 1 and 2 replicas. The last column counts the replicas (pids) that
answered /healthz after the load.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx2
import numpy as np

MAP_ID = "ros-tb3_sandbox"
PLANNER = "cprpn"
RADIUS_M = 0.1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """One ``cprpn serve`` process tree on loopback (its own store folder unless given)."""

    def __init__(self, config: Config, store: Path, port: int | None = None, log: Path | None = None) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = log or Path(tempfile.mkstemp(prefix="cprpn-fleet-", suffix=".log")[1])
        cmd = [sys.executable, "-m", "cprpn.cli", "serve", "--port", str(self.port), "--workers", str(config.workers),
               "--store", str(store)]
        cmd += ["--ray", "--replicas", str(config.processes)] if config.ray else ["--processes", str(config.processes)]
        if config.batch:
            cmd += ["--batch-window", "5"]
        if config.max_pending:
            cmd += ["--max-pending", str(config.max_pending)]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(cmd, stdout=open(self.log, "a"), stderr=subprocess.STDOUT, env=env)

    def wait_up(self, timeout_s: float = 180.0) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                raise RuntimeError(f"cprpn serve exited: {self.log.read_text()[-2000:]}")
            try:
                if httpx2.get(f"{self.url}/healthz", timeout=2).status_code == 200:
                    return time.monotonic() - t0
            except httpx2.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"cprpn serve did not come up in {timeout_s} s")

    def pids(self, tries: int = 40) -> set[int]:
        seen = set()
        for _ in range(tries):
            with httpx2.Client(timeout=5) as c:
                seen.add(c.get(f"{self.url}/healthz").json()["pid"])
        return seen

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


def shared_free(map_id: str = MAP_ID) -> np.ndarray:
    """The free mask of shared map ``map_id`` (its service id) inflated by RADIUS_M, as served."""
    from cprpn.bench.suites import default_maps_dir
    from cprpn.maps.io import load_map
    from cprpn.serve.store import shared_map_path

    return load_map(shared_map_path(default_maps_dir(), map_id)).inflate(RADIUS_M).free


def queries(n: int, seed: int = 0, map_id: str = MAP_ID) -> list[tuple[list[int], list[int]]]:
    """``n`` seeded (start, goal) pixel pairs on the inflated shared map, connected, far apart."""
    from cprpn.search.connectivity import free_components

    free = shared_free(map_id)
    labels = free_components(free)[0]
    cells = np.argwhere(free)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = cells[rng.integers(len(cells), size=2)]
        if labels[a[0], a[1]] == labels[b[0], b[1]] and np.hypot(*(a - b)) > 20:
            out.append(([int(a[1]), int(a[0])], [int(b[1]), int(b[0])]))
    return out


def plan_body(start, goal, map_id: str = MAP_ID, planner: str = PLANNER) -> dict:
    """The /v1/plan request every benchmark client sends (no layers: a robot needs the path)."""
    return {"map_id": map_id, "start": start, "goal": goal, "planner": planner, "robot_radius_m": RADIUS_M,
            "layers": False}


def path_ok(free: np.ndarray, report: dict, start, goal) -> bool:
    from cprpn.planning.validate import validate_path

    path = np.asarray(report.get("path_px") or [], float)
    return report.get("status") == "ok" and len(path) >= 2 and validate_path(free, path, tuple(start), tuple(goal)).ok


def closed_loop(url: str, clients: int, duration_s: float, qs, map_id: str = MAP_ID,
                planner: str = PLANNER) -> dict:
    """``clients`` threads sending requests back to back for ``duration_s``: throughput at
    saturation (the issue's processes-scaling measure), with latency and the client's CPU."""
    lat, codes, lock = [], {}, threading.Lock()
    t_end = time.monotonic() + duration_s

    def client(k: int) -> None:
        start, goal = qs[k % len(qs)]
        body = plan_body(start, goal, map_id, planner)
        with httpx2.Client(base_url=url, timeout=30) as c:
            while time.monotonic() < t_end:
                t0 = time.monotonic()
                try:
                    code = c.post("/v1/plan", json=body).status_code
                except httpx2.HTTPError:
                    code = "conn"
                with lock:
                    codes[code] = codes.get(code, 0) + 1
                    if code == 200:
                        lat.append(time.monotonic() - t0)

    cpu0, t0 = os.times(), time.monotonic()
    threads = [threading.Thread(target=client, args=(k,), daemon=True) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(duration_s + 60)
    wall, cpu1 = time.monotonic() - t0, os.times()
    lat.sort()
    total, ok = sum(codes.values()), codes.get(200, 0)
    return {"requests": total, "answered": ok, "answered_share": ok / total if total else 0.0,
            "throughput_rps": ok / wall, "p50_ms": 1e3 * statistics.median(lat) if lat else None,
            "p99_ms": 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None,
            "errors": total - ok - codes.get(503, 0), "503": codes.get(503, 0), "wrong": 0, "retried": 0,
            "codes": {str(k): v for k, v in codes.items()}, "recovery_s": None,
            "client_cpu_share": ((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)) / wall}


def fleet(url: str, robots: int, rate: float, duration_s: float, qs, free, on_half=None,
          map_id: str = MAP_ID, planner: str = PLANNER) -> dict:
    """Run the fleet; ``on_half()`` is called once, half way (the fault). Returns the tallies."""
    lat, codes, wrong, lock = [], {}, [0], threading.Lock()
    retried = [0]
    t_start = time.monotonic()
    fault_at: list[float] = []
    after_fault: list[tuple[float, float, bool]] = []  # (sent, done, answered) of requests after it

    def robot(k: int) -> None:
        start, goal = qs[k % len(qs)]
        body = plan_body(start, goal, map_id, planner)
        with httpx2.Client(base_url=url, timeout=30) as c:
            n = 0
            while True:
                due = t_start + (k / robots + n) / rate
                if due - t_start >= duration_s:
                    return
                time.sleep(max(0.0, due - time.monotonic()))
                n += 1
                t0 = time.monotonic()
                code, report = None, None
                for attempt in range(2):  # one retry on a failed request (a replica gone mid-request)
                    try:
                        r = c.post("/v1/plan", json=body)
                        code, report = r.status_code, (r.json() if r.status_code == 200 else None)
                    except httpx2.HTTPError:
                        code = "conn"
                    if code == 200:
                        break
                    if attempt == 0:
                        with lock:
                            retried[0] += 1
                dt = time.monotonic() - t0
                with lock:
                    codes[code] = codes.get(code, 0) + 1
                    if code == 200:
                        lat.append(dt)
                        if report and not path_ok(free, report, start, goal):
                            wrong[0] += 1
                    if fault_at:
                        after_fault.append((t0, time.monotonic(), code == 200))

    threads = [threading.Thread(target=robot, args=(k,), daemon=True) for k in range(robots)]
    cpu0 = os.times()
    for t in threads:
        t.start()
    if on_half is not None:
        time.sleep(duration_s / 2)
        fault_at.append(time.monotonic())
        on_half()
    for t in threads:
        t.join(duration_s + 120)
    wall = time.monotonic() - t_start
    cpu1 = os.times()
    total = sum(codes.values())
    ok = codes.get(200, 0)
    lat.sort()
    return {"requests": total, "answered": ok, "answered_share": ok / total if total else 0.0,
            "throughput_rps": ok / wall, "p50_ms": 1e3 * statistics.median(lat) if lat else None,
            "p99_ms": 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None,
            "errors": total - ok - codes.get(503, 0), "503": codes.get(503, 0), "wrong": wrong[0],
            "retried": retried[0], "codes": {str(k): v for k, v in codes.items()},
            "client_cpu_share": ((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)) / wall,
            "recovery_s": _recovery_s(after_fault, fault_at[0]) if fault_at else None}


def _recovery_s(after: list[tuple[float, float, bool]], fault: float) -> float | None:
    """Seconds from the fault until the first answer to a request sent after the last failed one
    (no failure: until the first answer after the fault): how long the fleet went unserved."""
    failed = [sent for sent, _, ok in after if not ok]
    since = max(failed) if failed else fault
    done = [end for sent, end, ok in after if ok and sent >= since]
    return min(done) - fault if done else None


class Config:
    """One service configuration, from its name (see the module's docstring)."""

    def __init__(self, text: str) -> None:
        m = re.fullmatch(r"(r?)(\d+(?:-\d+)?)x(\d+)(b?)(?:p(\d+))?", text)
        if m is None or ("-" in m[2] and not m[1]):
            raise ValueError(f"configuration {text!r} is not [r]PxW[b][pN] (P may be MIN-MAX with r)")
        self.ray, self.batch = bool(m[1]), bool(m[4])
        self.processes, self.workers = m[2].replace("-", ":"), int(m[3])  # MIN:MAX: Ray autoscaling
        self.max_pending = int(m[5]) if m[5] else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=40)
    ap.add_argument("--rate", type=float, default=1.0, help="plans per second per robot")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of load per run")
    ap.add_argument("--configs", nargs="*", default=["1x1", "2x1"], help="[r]PxW[b][pN] per run")
    ap.add_argument("--fault-config", default="2x1", help="the configuration the fault runs use")
    ap.add_argument("--fault", nargs="*", default=[], choices=["kill", "restart", "corrupt"])
    ap.add_argument("--closed", type=int, default=0, metavar="K",
                    help="instead of the fleet: K clients sending back to back (throughput at saturation)")
    ap.add_argument("--map", default=MAP_ID, help=f"shared map id the robots plan on (default {MAP_ID})")
    ap.add_argument("--planner", default=PLANNER, help=f"planner every request names (default {PLANNER})")
    ap.add_argument("--out", default=None, help="append one JSON line per run here")
    a = ap.parse_args(argv)
    if a.robots > 200 or a.duration > 600 or a.rate > 20:
        ap.error("bounded: at most 200 robots, 20 plans/s each, 600 s")
    free = shared_free(a.map)
    qs = queries(16, map_id=a.map)
    runs = [(c, None) for c in a.configs] + [(a.fault_config, f) for f in a.fault]
    print("| run | requests | answered | req/s | p50 ms | p99 ms | errors | 503 | wrong | retried | "
          "recovery s | client CPU | replicas |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for config, fault in runs:
        cfg = Config(config)
        with tempfile.TemporaryDirectory(prefix="cprpn-fleet-store-") as store:
            svc = Service(cfg, Path(store))
            holder = {"svc": svc}
            try:
                svc.wait_up()
                httpx2.post(f"{svc.url}/v1/plan", json=plan_body(*qs[0], a.map, a.planner),
                            timeout=60)  # warm every path once
                on_half = None
                if fault == "kill":
                    victim = next(iter(svc.pids()))
                    on_half = lambda: os.kill(victim, signal.SIGKILL)  # noqa: E731
                elif fault == "restart":
                    up = httpx2.post(f"{svc.url}/v1/maps", files=[(
                        "files", ("m.npy", _npy(np.ones((50, 60), bool))))], timeout=30).json()["id"]

                    def on_half():
                        svc.stop()
                        holder["svc"] = Service(cfg, Path(store), port=svc.port, log=svc.log)
                elif fault == "corrupt":
                    up = httpx2.post(f"{svc.url}/v1/maps", files=[(
                        "files", ("m.npy", _npy(np.zeros((50, 60), bool))))], timeout=30).json()["id"]
                    (Path(store) / f"u-{'0' * 64}.npz").write_bytes(b"garbage")

                    def on_half():
                        assert httpx2.get(f"{svc.url}/v1/maps/{up}", timeout=10).status_code == 200
                        assert httpx2.get(f"{svc.url}/v1/maps/u-{'0' * 64}", timeout=10).status_code == 404
                res = closed_loop(svc.url, a.closed, a.duration, qs, a.map, a.planner) if a.closed else \
                    fleet(svc.url, a.robots, a.rate, a.duration, qs, free, on_half, a.map, a.planner)
                res["replicas_seen"] = len(holder["svc"].pids())
                if fault == "restart":  # the upload survived the restart (the store)
                    assert httpx2.get(f"{svc.url}/v1/maps/{up}", timeout=10).status_code == 200
            finally:
                holder["svc"].stop()
        name = config + (f" + {fault}" if fault else "") + (f" ({a.closed} clients, closed loop)" if a.closed else "")
        if a.map != MAP_ID or a.planner != PLANNER:
            name += f" ({a.planner}, {a.map})"
        rec = res.get("recovery_s")
        print(f"| {name} | {res['requests']} | {100 * res['answered_share']:.1f} % | {res['throughput_rps']:.1f} | "
              f"{res['p50_ms'] or float('nan'):.0f} | {res['p99_ms'] or float('nan'):.0f} | {res['errors']} | "
              f"{res['503']} | {res['wrong']} | {res['retried']} | "
              f"{'' if rec is None else f'{rec:.2f}'} | {100 * res['client_cpu_share']:.0f} % | "
              f"{res['replicas_seen']} |", flush=True)
        if a.out:
            with open(a.out, "a") as fh:
                fh.write(json.dumps({"run": name, "robots": a.robots, "rate": a.rate, "duration_s": a.duration,
                                     "map": a.map, "planner": a.planner, **res}) + "\n")
    return 0


def _npy(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


if __name__ == "__main__":
    raise SystemExit(main())
