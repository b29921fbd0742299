"""``cprpn serve`` and ``cprpn ros`` as commands: bad options are one line and exit 1; the server
starts on loopback, answers, and stops promptly on SIGINT (130, as the README says) and SIGTERM
(143), without a traceback."""
import os
import signal
import socket

import pytest

from .conftest import start_serve, stop_process, wait_up

from cprpn.cli import main

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")


@pytest.mark.parametrize("argv, words", [
    (["serve", "--port", "0"], "--port"),
    (["serve", "--workers", "0", "--no-maps"], "workers"),
    (["ros", "--planner", "nope"], "unknown planner"),
    (["ros", "--robot-radius=-1"], "--robot-radius"),
    (["ros", "--robot-radius", "11"], "--robot-radius must be a number of metres in [0, 10]"),
    (["ros", "--threshold", "1.5"], "--threshold must be a number in [0, 1]"),
    (["ros", "--time-limit=-2"], "--time-limit"),
    (["serve", "--host", "999.1.1.1", "--no-maps"], "--host '999.1.1.1' is not an IPv4 address"),
    (["serve", "--host", "no-such-host.invalid", "--no-maps"], "--host"),
    (["serve", "--replicas", "2", "--no-maps"], "--ray-address and --replicas need --ray"),
    (["serve", "--ray", "--processes", "2", "--no-maps"], "not with --processes"),
    (["serve", "--ray", "--replicas", "3:2", "--no-maps"], "--replicas must be N or MIN:MAX"),
    (["serve", "--ray", "--replicas", "two", "--no-maps"], "--replicas must be N or MIN:MAX"),
    (["serve", "--ray", "--replica-cpus", "0", "--no-maps"], "--replica-cpus and --target-ongoing"),
])
def test_bad_options_are_one_line_and_exit_1(argv, words, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0]


def test_port_in_use_is_one_line(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        assert main(["serve", "--no-maps", "--port", str(s.getsockname()[1])]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot listen on 127.0.0.1" in err[0]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_cprpn_serve_starts_answers_and_stops(tmp_path, sig, code):
    proc, url, log = start_serve(tmp_path, "--no-maps", "--workers", "1",
                                 env={**os.environ, "CPRPN_STORE": str(tmp_path / "store")})
    try:
        wait_up(proc, url, log, 90)
        r = httpx2.get(f"{url}/healthz", timeout=2)
        assert r.status_code == 200 and r.json()["workers"] == 1 and r.json()["maps"] == 0
        assert httpx2.get(f"{url}/", timeout=5).status_code == 200
    finally:
        rc, took = stop_process(proc, sig, 30)
    text = log.read_text()
    assert rc == code, text
    assert took < 10, text
    assert "Traceback" not in text and f"stopped ({signal.Signals(sig).name})" in text, text
    assert f"{url}/" in text


def test_ray_replica_counts_become_serve_deployment_options():
    """A fixed count, or autoscaling bounds; each replica admits what its own gate admits."""
    from cprpn.serve.ray_serve import ReplicaSet, parse_replicas

    assert parse_replicas("2") == (2, 2) and parse_replicas("1:4") == (1, 4)
    fixed = ReplicaSet((2, 2)).deployment_options(max_ongoing=8)
    assert fixed["num_replicas"] == 2 and "autoscaling_config" not in fixed
    assert fixed["max_ongoing_requests"] == 8 and fixed["max_queued_requests"] == 16
    auto = ReplicaSet((1, 4), cpus=0.5, target_ongoing=3).deployment_options(max_ongoing=8)
    assert "num_replicas" not in auto and auto["ray_actor_options"] == {"num_cpus": 0.5}
    assert auto["autoscaling_config"] == {"min_replicas": 1, "max_replicas": 4, "initial_replicas": 1,
                                          "target_ongoing_requests": 3}


def test_a_store_that_is_not_a_writable_folder_is_one_line(tmp_path, capsys):
    """--store naming a file, or a folder under a file: one line naming the option, exit 1."""
    a_file = tmp_path / "maps.txt"
    a_file.write_text("not a folder")
    for store, why in ((a_file, "it is a file"), (a_file / "sub", "Not a directory")):
        assert main(["serve", "--no-maps", "--store", str(store)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"cprpn serve: error: --store must be a writable folder: {store} ({why})"], err
