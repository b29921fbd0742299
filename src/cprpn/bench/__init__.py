"""The benchmark harness behind ``cprpn bench``: suites, method plug-ins, runner, report, figures.

Python use::

    from cprpn.bench import BenchConfig, run_bench, write_report
    run_bench(BenchConfig(out="runs/bench", suites=["dense"], n=50, methods=["astar", "cprpn"]))
    write_report("runs/bench")  # -> runs/bench/report/README.md
"""
from cprpn.bench.methods import METHODS, MethodSpec, get_method, method_names, register_method
from cprpn.bench.report import load_results, summarize, write_report
from cprpn.bench.runner import BenchConfig, run_bench
from cprpn.bench.store import merge_dirs
from cprpn.bench.suites import BenchQuery, build_problems, problem_free, suite_specs

__all__ = ["METHODS", "BenchConfig", "BenchQuery", "MethodSpec", "build_problems", "get_method",
           "load_results", "merge_dirs", "method_names", "problem_free", "register_method",
           "run_bench", "suite_specs", "summarize", "write_report"]
