"""``cprpn bench``: regenerate the paper's evaluation (Table I/II, figures) on the same problems.

    cprpn bench --quick                                   # seconds: tiny maps, CI
    cprpn bench --suite dense sparse --n 500 --workers 2  # the README numbers
    cprpn bench --shard 0/4 --out runs/b0 ...             # one of 4 machines
    cprpn bench merge runs/b0 runs/b1 runs/b2 runs/b3 --out runs/bench
    cprpn bench report runs/bench                         # re-render the report only
    cprpn bench --suite dense sparse large --large-n 20 --methods cprpn astar anyangle informed-rrtstar
                                                          # Table I + the scaling table
    cprpn bench --suite families --n 100 --methods cprpn astar anyangle  # per-family suites
    cprpn bench --suite dense --contention 2 --out runs/bench-busy   # beside 2 busy processes
    cprpn bench report runs/bench --compare runs/bench-busy          # quiet vs contention
"""
from __future__ import annotations

import argparse

from cprpn.errors import ConfigError


def _ablation(text: str) -> tuple[str, str]:
    name, sep, ckpt = text.partition("=")
    if not sep or not name.strip() or not ckpt.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=CHECKPOINT, got {text!r}")
    return name.strip(), ckpt.strip()


def register(subparsers) -> None:
    subparsers.add_parser("bench", help="benchmark every planner on the same problems; writes a report",
                          fill=add_arguments)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``cprpn bench`` and its merge/report subcommands (added on first use: the
    suite and method names live in cprpn.bench)."""
    from cprpn.bench.methods import method_names
    from cprpn.bench.suites import (LARGE_N, LARGE_QUICK_N, LARGE_QUICK_SIZES_PX, LARGE_SIZES_PX,
                                    SUITE_NAMES)

    p.description = ("Run methods on held-out forest and procedural-family suites and real maps, "
                     "then write a report folder (Markdown + PNG + CSV/JSONL) with Table I beside "
                     "the paper's numbers. Subcommands: 'merge DIR... --out DIR' joins shard "
                     "folders, 'report DIR' re-renders a report.")
    p.add_argument("--suite", nargs="+", default=None, choices=list(SUITE_NAMES), metavar="SUITE",
                   help=f"suites to run ({', '.join(SUITE_NAMES)}; default: dense, sparse and real "
                        "(where its maps are found); large = forests at the training scale, one "
                        "suite per --sizes; family-NAME = held-out maps of a procedural family "
                        "(--size px), families = every family-NAME")
    p.add_argument("--suite-dir", nargs="+", default=[], metavar="DIR",
                   help="extra suites: every .yaml/.map map in each folder")
    p.add_argument("--maps-dir", default=None, metavar="DIR",
                   help="folder of the 'real' suite (default: $CPRPN_MAPS_DIR or ../shared/maps)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help=f"methods to run (default: all; --quick: the fast ones). Known: "
                        f"{', '.join(method_names())}")
    p.add_argument("--n", type=int, default=None,
                   help="problems per suite (forest: maps x pairs; folders: spread over maps; "
                        "not the large suite: --large-n); default 100, --quick 2")
    p.add_argument("--quick", action="store_true",
                   help="CI mode: 128 px forests, maps <= 200 px, n=2, 0.5 s sampling limit")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    p.add_argument("--shard", default="0/1", metavar="I/N", help="run shard I of N of the problems")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default runs/bench, --quick runs/bench-quick)")
    p.add_argument("--resume", action="store_true", help="continue the results already in --out")
    p.add_argument("--fresh", action="store_true", help="delete the results already in --out first")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="time limit per problem of the sampling planners (default 90 s, --quick 0.5)")
    p.add_argument("--weights", default=None, metavar="CKPT",
                   help="checkpoint of the learned methods (default: the shipped weights)")
    p.add_argument("--backend", default=None,
                   help="inference backend of the learned methods (default: the planner's 'auto')")
    p.add_argument("--ablation", nargs="+", type=_ablation, default=[], metavar="NAME=CKPT",
                   help="Table II variants: CP-RPN with another checkpoint (names no-dat-no-aux, "
                        "no-aux, no-deconv line up with the paper's rows)")
    p.add_argument("--seed", type=int, default=0, help="seed of the real-map pair sampling")
    p.add_argument("--size", type=int, default=None, metavar="PX",
                   help="forest and family map size (default 480, --quick 128)")
    p.add_argument("--sizes", type=int, nargs="+", default=None, metavar="PX",
                   help="map sides of the large suite (default "
                        f"{' '.join(map(str, LARGE_SIZES_PX))}; --quick "
                        f"{' '.join(map(str, LARGE_QUICK_SIZES_PX))})")
    p.add_argument("--large-n", type=int, default=None, metavar="N",
                   help=f"problems per map size of the large suite (default {LARGE_N}, --quick "
                        f"{LARGE_QUICK_N})")
    p.add_argument("--contention", type=int, default=0, metavar="N",
                   help="run beside N busy processes (one core each) that the bench starts and "
                        "stops itself; recorded in bench.json (default 0: quiet). Use its own "
                        "--out, then 'bench report QUIET --compare BUSY'")
    p.add_argument("--pairs-per-map", type=int, default=1,
                   help="start/goal pairs per forest or family environment, large suite too "
                        "(default 1: one map per problem)")
    p.add_argument("--halfwidth", type=float, default=10.0,
                   help="half-width (px) of the ground-truth corridor of the oracle methods")
    p.add_argument("--examples", type=int, default=2, help="example problems drawn per suite")
    p.add_argument("--warmup", type=int, default=1,
                   help="least untimed warm-up solves per planner build (0: none; learned "
                        "methods do at least 3 and more while still speeding up)")
    p.add_argument("--no-report", action="store_true", help="skip rendering the report")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the report path")
    k = p.add_argument_group(
        "kinematic robots", "With --robot car or dubins the bench poses seeded (x, y, θ) queries "
        "(cprpn.bench.kinematic: dense/sparse forests, large-N; default methods hybrid-astar and "
        "cprpn-hybrid, 50 queries, 5 s) and writes OUT/results.jsonl and OUT/summary.md; it takes "
        "--suite, --n, --size, --methods, --time-limit, --weights, --resume, --out and -q.")
    k.add_argument("--robot", choices=["car", "dubins"], default=None, help="bench a car or dubins robot")
    k.add_argument("--turning-radius", type=float, default=None, metavar="R",
                   help="minimum turning radius in metres (default 0.5)")
    k.add_argument("--footprint", default=None, metavar="L,W[,OFFSET]",
                   help="rectangle footprint in metres (default: cprpn.kinematics.robot.DEFAULT_FOOTPRINT_M, "
                        "a 0.5 x 0.3 m rectangle)")
    p.set_defaults(func=run)

    sub = p.add_subparsers(dest="bench_command", metavar="{merge,report}")
    m = sub.add_parser("merge", help="join shard folders of one bench into one folder + report",
                       description="Join the shard folders of one bench (same problems) into one "
                                   "folder; a (method, problem) result found twice is kept once.")
    m.add_argument("dirs", nargs="+", metavar="DIR",
                   help="shard folders written by 'cprpn bench --shard I/N --out DIR'")
    m.add_argument("--out", required=True, metavar="DIR",
                   help="merged folder: empty, new, or one of the shard folders")
    m.add_argument("--no-report", action="store_true", help="skip rendering the merged report")
    m.set_defaults(func=merge)
    r = sub.add_parser("report", help="re-render the report of a bench folder")
    r.add_argument("dir", metavar="DIR", help="bench folder (holds problems.jsonl and results/)")
    r.add_argument("--compare", nargs="+", default=[], metavar="DIR",
                   help="folders with the same problems run at other --contention levels: their "
                        "median times go beside DIR's (report/contention.md)")
    r.set_defaults(func=report)


def check_checkpoints(args) -> None:
    """Every checkpoint the bench would load (--weights, --ablation), loaded once up front: a
    file that is not a CP-RPN checkpoint is bad input (exit 1, one line) before any problem runs,
    not a report of failed problems. And --backend onnx needs its extra."""
    from cprpn.cli import check_backend

    check_backend(args.backend)
    given = ([("--weights", args.weights)] if args.weights else []) + \
        [(f"--ablation {name}", ckpt) for name, ckpt in args.ablation]
    if not given:
        return
    from cprpn.errors import WeightsError
    from cprpn.models.checkpoint import load_model

    for option, path in given:
        try:
            load_model(path)
        except WeightsError as e:
            raise WeightsError(f"{option}: {e}") from None


def run_kinematic(args) -> int:
    """``cprpn bench --robot car|dubins``: the kinematic bench (cprpn.bench.kinematic)."""
    from cprpn.bench import kinematic as K
    from cprpn.cli.plan_cmd import parse_footprint
    from cprpn.kinematics.robot import robot_from_options

    from cprpn.kinematics.robot import DEFAULT_FOOTPRINT_M

    footprint = DEFAULT_FOOTPRINT_M if args.footprint is None else parse_footprint(args.footprint)
    robot = robot_from_options(args.robot, args.turning_radius, footprint)
    methods = args.methods or list(K.DEFAULT_METHODS)
    from cprpn.planning.registry import capabilities, planner_names

    bad = [m for m in methods if m not in planner_names() or not capabilities(m).kinematic]
    if bad:
        raise ConfigError(f"--robot {args.robot}: {', '.join(bad)} plan for a point robot; use kinematic "
                          f"planners (hybrid-astar, cprpn-hybrid, rs-rrtstar, cprpn-rs-rrtstar, ...)")
    kw = {m: {"weights": args.weights} for m in methods if capabilities(m).region_rule and args.weights}
    suites = []
    for name in args.suite or ["dense"]:  # large: one suite per --sizes (default 1920)
        suites += [f"large-{side}" for side in (args.sizes or [1920])] if name == "large" else [name]
    text = K.run(args.out or "runs/bench-kinematic", suites, args.n or 50, robot, methods,
                 args.time_limit or K.DEFAULT_TIME_LIMIT_S, size_px=args.size, resume=args.resume,
                 planner_kwargs=kw, verbose=not args.quiet)
    print(text)
    return 0


def run(args) -> int:
    from cprpn.bench.report import write_report
    from cprpn.bench.runner import BenchConfig, parse_shard, run_bench

    if args.robot is not None:
        return run_kinematic(args)
    names = [n for n, _ in args.ablation]
    if len(set(names)) != len(names):
        raise ConfigError("an --ablation name is given twice")
    check_checkpoints(args)
    cfg = BenchConfig(
        out=args.out or ("runs/bench-quick" if args.quick else "runs/bench"),
        suites=args.suite, suite_dirs=args.suite_dir,
        maps_dir=args.maps_dir, methods=args.methods, n=args.n, quick=args.quick,
        workers=args.workers, shard=parse_shard(args.shard), resume=args.resume, fresh=args.fresh,
        time_limit_s=args.time_limit, weights=args.weights, backend=args.backend,
        ablations=dict(args.ablation),
        seed=args.seed, size_px=args.size, sizes=args.sizes, large_n=args.large_n,
        pairs_per_map=args.pairs_per_map,
        contention=args.contention,
        halfwidth_px=args.halfwidth, n_examples=args.examples, warmup=args.warmup,
        verbose=not args.quiet)
    res = run_bench(cfg)
    if args.no_report:
        print(f"results: {res['out']}/results")
    else:
        print(f"report: {write_report(res['out'])}/README.md")
    return 0


def merge(args) -> int:
    from cprpn.bench.report import write_report
    from cprpn.bench.store import merge_dirs

    res = merge_dirs(args.dirs, args.out)
    print(f"merged {res['records']} results into {res['out']}" +
          ("" if args.no_report else f"; report: {write_report(res['out'])}/README.md"))
    return 0


def report(args) -> int:
    from cprpn.bench.report import write_report
    from cprpn.bench.store import problems_file

    if not problems_file(args.dir).is_file():
        raise ConfigError(f"{args.dir} is not a bench folder (no problems.jsonl)")
    print(f"report: {write_report(args.dir, compare=args.compare)}/README.md")
    return 0
