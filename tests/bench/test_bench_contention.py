"""Contention mode (``cprpn bench --contention N``): busy processes start, spin, stop, are bounded
on their own, and the level is recorded per folder and compared in the report."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cprpn.bench.contention import Contention
from cprpn.cli import main
from cprpn.errors import ConfigError


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a reaper that never comes counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")


def _cpu_ticks(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def _wait_gone(pid: int, timeout_s: float = 10.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc")


def test_busy_processes_spin_inside_the_block_and_are_gone_after() -> None:
    with Contention(1) as load:
        (pid,) = load.pids
        ticks = _cpu_ticks(pid)
        time.sleep(0.3)
        assert _alive(pid) and _cpu_ticks(pid) > ticks  # it burns CPU
    assert not _alive(pid) and not load.ended_early
    with Contention(0) as none:
        assert none.pids == []


def test_an_error_in_the_block_still_stops_them() -> None:
    with pytest.raises(RuntimeError), Contention(2) as load:
        pids = load.pids
        raise RuntimeError("boom")
    assert len(pids) == 2 and not any(_alive(p) for p in pids)


def test_busy_processes_end_by_themselves() -> None:
    with Contention(1, max_s=0.3) as load:
        (pid,) = load.pids
        assert _wait_gone(pid, 5.0)  # its own deadline
    assert load.ended_early
    # the bench killed without cleanup: the busy process notices its parent is gone
    code = ("import sys, time; from cprpn.bench.contention import Contention\n"
            "c = Contention(1).__enter__(); print(c.pids[0], flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
        parent.kill()
        parent.wait()
        assert _wait_gone(child), "busy process outlived its parent"
    finally:
        parent.kill()
        parent.stdout.close()


def test_bad_levels_are_config_errors() -> None:
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError):
            Contention(bad)


@pytest.mark.slow
def test_contention_run_records_the_level_and_the_report_compares(tmp_path: Path, capsys) -> None:
    base = ["bench", "--quick", "--suite", "dense", "--methods", "astar", "anyangle", "-q"]
    quiet, busy = tmp_path / "quiet", tmp_path / "busy"
    assert main(base + ["--out", str(quiet), "--no-report"]) == 0
    t0 = time.monotonic()
    assert main(base + ["--out", str(busy), "--contention", "1", "--no-report"]) == 0
    assert time.monotonic() - t0 < 60
    meta = json.loads((busy / "bench.json").read_text())
    run = meta["runs"][-1]
    assert meta["contention"] == 1 and run["contention"] == 1 and not run["contention_ended_early"]
    assert len(run["contention_pids"]) == 1 and not _alive(run["contention_pids"][0])
    assert json.loads((quiet / "bench.json").read_text())["contention"] == 0
    # one folder, one load level; merging two levels is refused, comparing them is the way
    assert main(base + ["--out", str(quiet), "--contention", "2", "--resume", "--no-report"]) == 1
    assert main(["bench", "merge", str(quiet), str(busy), "--out", str(tmp_path / "m"),
                 "--no-report"]) == 1
    err = capsys.readouterr().err
    assert "beside 0 busy processes" in err and "--compare" in err
    assert main(["bench", "report", str(busy), "--compare", str(quiet)]) == 0
    table = (busy / "report" / "contention.md").read_text()
    header = table.splitlines()[0]
    assert header.index("median s (quiet)") < header.index("median s (1 busy)")  # lowest level first
    assert "median x (1 busy / quiet)" in header
    assert "| dense | astar |" in table and "| dense | anyangle |" in table
    readme = (busy / "report" / "README.md").read_text()
    assert "## Quiet vs contention" in readme and "**Contention**: measured beside 1 busy" in readme
    other = tmp_path / "other"  # other problems: refused with one line
    assert main(["bench", "--quick", "--suite", "dense", "--n", "1", "--methods", "astar", "-q",
                 "--out", str(other), "--no-report"]) == 0
    assert main(["bench", "report", str(busy), "--compare", str(other)]) == 1
    assert "same problems" in capsys.readouterr().err
    assert os.path.isdir(quiet / "results")
