"""Every command and Python snippet of README.md runs as written.

Shell lines of the ```bash blocks run in a scratch folder laid out like a checkout (its parent
holds ``shared/maps``, so ``../shared/maps/...`` resolves as it does beside the repository), with
this interpreter's ``cprpn`` first on PATH. Only the commands listed in NOT_VERBATIM are not run
as written; each says why and what is done instead. Every ```python block is saved as a script
and run by a fresh interpreter, as a user would run it (so worker processes re-import it).
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from cprpn.bench.suites import default_maps_dir  # the shared maps, as tests/conftest.py finds them
from cprpn.cli import build_parser

SHARED_MAPS = default_maps_dir()

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CI_SCRIPT = ROOT / ".ci" / "run"
MAX_LINES = 250  # the README is the way in; tables, experiments and history live in docs/
PARSE_ONLY = "parse"  # check the command line against the real parser, do not run it
# installing is what made this test run; installing again needs the network, root and minutes
INSTALL_PREFIXES = ("pip install ", "apt-get ")
NOT_VERBATIM: dict[str, str | None] = {
    # the test suite itself
    "pytest": None,
    # the same command on a 96 px forest: at 480 px its six forward passes take ~20 s on a loaded
    # 2-core machine
    "cprpn demo": "cprpn demo --size 96",
    # servers: they run until stopped (their own tests start them); checked to parse
    "cprpn serve": PARSE_ONLY,
    "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=57 cprpn ros": PARSE_ONLY,
    # about 3 minutes of benchmark
    "cprpn bench --suite dense sparse --n 100 --workers 1 --time-limit 5 --out out/bench-forest "
    "--fresh": PARSE_ONLY,
    # about 2 minutes of benchmark (Table I and II with every learned baseline)
    "cprpn bench --suite dense --n 50 --workers 1 --time-limit 5 --out out/bench-table1 --fresh "
    "--methods cprpn rrtstar informed-rrtstar unet-rrtstar mpt-rrtstar mpt-irrtstar mpt-rrtstar-ee "
    "mpnet mpnet-neural anyangle astar --ablation full=src/cprpn/weights/ablations/full.pt "
    "no-aux=src/cprpn/weights/ablations/no-aux.pt "
    "no-dat-no-aux=src/cprpn/weights/ablations/no-dat-no-aux.pt "
    "no-deconv=src/cprpn/weights/ablations/no-deconv.pt": PARSE_ONLY,
}
TIMEOUT_S = 300
ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(encoding="utf-8"), re.S | re.M)


def shell_commands() -> list[str]:
    """Each command of the bash blocks (continuations joined, comments dropped, ``&&`` split)."""
    out = []
    for block in _blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            tokens = shlex.split(line, comments=True)
            while tokens:
                cut = tokens.index("&&") if "&&" in tokens else len(tokens)
                out.append(shlex.join(tokens[:cut]))
                tokens = tokens[cut + 1:]
    return out


def _env() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


@pytest.fixture()
def checkout(tmp_path) -> Path:
    """An empty folder whose ../shared/maps are the shared maps."""
    work = tmp_path / "repo"
    work.mkdir()
    if SHARED_MAPS is not None and SHARED_MAPS.is_dir():
        (tmp_path / "shared").symlink_to(SHARED_MAPS.parent, target_is_directory=True)
    return work


def test_extraction_finds_the_documented_commands():
    cmds = shell_commands()
    assert any(c.startswith("cprpn plan ") and "-1.5,-0.5" in c for c in cmds)
    assert "cprpn demo" in cmds and len(_blocks("python")) >= 1
    # every exception is still in the README (a stale entry would hide a changed command)
    assert set(NOT_VERBATIM) <= set(cmds)


def ci_test_line() -> str:
    """The command line .ci/run runs: the line after its ``# README test line:`` comment."""
    lines = CI_SCRIPT.read_text(encoding="utf-8").splitlines()
    marker = next(i for i, line in enumerate(lines) if line.strip() == "# README test line:")
    return lines[marker + 1].strip()


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines (at most {MAX_LINES}): move detail to docs/"


def test_ci_runs_the_readme_test_line():
    """CI runs exactly the README's test line, and the README's first block has both set-up lines."""
    line = ci_test_line()
    first_block = _blocks("bash")[0]
    assert line in first_block.splitlines(), f".ci/run runs {line!r}, which the README does not show"
    assert first_block.splitlines()[0].startswith("pip install . && cprpn demo")
    assert line.endswith("&& pytest") and "'.[test,ros,serve,ray]'" in line


def test_examples_write_under_out():
    """What the README's commands write goes under out/ (git-ignored), never the repository root."""
    for cmd in shell_commands():
        argv = shlex.split(cmd)
        for opt in ("--out", "--png"):
            if opt in argv:
                assert argv[argv.index(opt) + 1].startswith("out/"), cmd


@pytest.mark.slow
@pytest.mark.parametrize("cmd", shell_commands())
def test_readme_command(cmd, checkout):
    todo = NOT_VERBATIM.get(cmd, cmd)
    if (cmd in NOT_VERBATIM and todo is None) or cmd.startswith(INSTALL_PREFIXES):
        pytest.skip("not run here: see NOT_VERBATIM / INSTALL_PREFIXES")
    if "../shared/" in cmd and (SHARED_MAPS is None or not SHARED_MAPS.is_dir()):
        pytest.skip("shared maps not found")
    argv = shlex.split(todo if todo != PARSE_ONLY else cmd)
    env = _env()
    while argv and ENV_ASSIGNMENT.match(argv[0]):  # VAR=value before the command
        key, _, value = argv.pop(0).partition("=")
        env[key] = value
    assert argv[0] == "cprpn", cmd
    if todo == PARSE_ONLY:
        build_parser().parse_args(argv[1:])  # SystemExit (a failure) on any unknown option
        return
    res = subprocess.run(argv, cwd=checkout, env=env, capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    assert res.returncode == 0, f"{cmd}\n{res.stdout}\n{res.stderr}"
    assert "Traceback" not in res.stderr
    for opt in ("--out", "--png"):  # what the command says it writes is there
        if opt in argv and argv[0:2] != ["cprpn", "bench"]:
            assert (checkout / argv[argv.index(opt) + 1]).is_file(), opt
    if argv[:2] == ["cprpn", "demo"]:
        assert (checkout / "out" / "cprpn_demo.png").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_blocks("python"))))
def test_readme_python_snippet(index, checkout):
    code = _blocks("python")[index]
    if "build_dataset(" in code:  # it starts workers: the guard must be shown
        assert 'if __name__ == "__main__":' in code
    script = checkout / f"readme_snippet_{index}.py"
    script.write_text(code, encoding="utf-8")
    res = subprocess.run([sys.executable, script.name], cwd=checkout, env=_env(),
                         capture_output=True, text=True, timeout=TIMEOUT_S)
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    # it prints what its comments say: statuses "ok", validations True (a fresh process pays its
    # one-time loading before the deadline's clock starts)
    assert not re.search(r"^(timeout|no_path|not_found|invalid_input|False)\b", res.stdout, re.M), res.stdout
