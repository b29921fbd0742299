"""Planner capabilities: declared once on the classes, asked of the registry by name.

For every registered name the registry's answer (:func:`cprpn.planning.registry.capabilities`,
read from the classes without building) must agree with the planner it builds: the built
planner's own capabilities and ``kinematic``, the parts of a composition, the options each
capability promises (a heuristic weight, CP-RPN's threshold) and refuses, a sampling planner's
stop condition, the cost-penalty check. Asking about one planner imports its modules only, and
no list of planner names is left anywhere in the sources.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cprpn.errors import ConfigError
from cprpn.planning.capabilities import FIELDS, Capabilities
from cprpn.planning.compose import ProposeThenPlan
from cprpn.planning.registry import COMPOSED, PLANNERS, capabilities, get_planner, planner_names, planners_with
from cprpn.search.costmap import check_cost_penalty

NAMES = planner_names()
SRC = Path(__file__).resolve().parents[2] / "src" / "cprpn"
# what the capabilities replaced: lists of names, a module path test, a name test
REMOVED = ("CPRPN_PLANNERS", "KINEMATIC_PLANNERS", "WEIGHTED_PLANNERS", "THRESHOLD_PLANNERS",
           "COST_AWARE_PLANNERS", "SAMPLING_MODULES", "is_kinematic", "takes_region_rule")


@pytest.fixture(scope="module")
def build(tiny_ckpt, tiny_baseline_kwargs):
    """``build(name, **extra)``: the registered planner (CP-RPN's on a tiny checkpoint, the
    learned baselines on tiny models); skips a baseline whose module is not there."""
    def make(name: str, **extra):
        kw = {"weights": tiny_ckpt, "backend": "inference_mode"} if capabilities(name).region_rule \
            else tiny_baseline_kwargs(name)
        if kw is None:
            pytest.skip(f"planner {name!r}: its module is not available")
        return get_planner(name, **kw, **extra)
    return make


@pytest.mark.parametrize("name", NAMES)
def test_declared_capabilities_agree_with_the_built_planner(build, name):
    declared = capabilities(name)
    assert isinstance(declared, Capabilities)
    planner = build(name)
    assert planner.capabilities == declared
    assert planner.kinematic == declared.kinematic
    assert not (declared.cost_aware and declared.kinematic)  # a kinematic search has no cost twin
    assert not (declared.protocols and not declared.sampling)
    # a sampling planner improves its path until its stop condition; the others finish by default
    assert (planner.default_stop() is not None) == declared.sampling
    if declared.region_rule:
        assert planner.predictor is not None  # the services share it between variants


@pytest.mark.parametrize("name", NAMES)
def test_a_composition_has_the_parts_the_registry_names(build, name):
    planner = build(name)
    assert isinstance(planner, ProposeThenPlan) == (name in COMPOSED)
    if name not in COMPOSED:
        return
    module, proposer, inner = COMPOSED[name]
    assert type(planner.proposer).__name__ == proposer and type(planner.proposer).__module__ == module
    inner_module, inner_class, inner_fixed = PLANNERS[inner]
    assert (type(planner.planner).__module__, type(planner.planner).__name__) == (inner_module, inner_class)
    for key, value in inner_fixed.items():  # e.g. the OMPL algorithm, masked
        assert getattr(planner.planner, key) == value, (name, key)
    assert planner.planner.region_role is not None


@pytest.mark.parametrize("name", NAMES)
def test_weighted_planners_take_a_heuristic_weight_and_the_others_refuse_it(build, name):
    if capabilities(name).weighted:
        planner = build(name, heuristic_weight=1.5)
        inner = planner.planner if isinstance(planner, ProposeThenPlan) else planner
        assert inner.heuristic_weight == 1.5
    else:
        with pytest.raises((TypeError, ConfigError)):
            build(name, heuristic_weight=1.5)


@pytest.mark.parametrize("name", NAMES)
def test_region_rule_planners_take_a_threshold_and_the_others_refuse_it(build, name):
    if capabilities(name).region_rule:
        planner = build(name, threshold=0.4)
        learned = getattr(planner, "learned", planner)  # auto: its cprpn
        assert learned.rule is not None
    else:
        with pytest.raises((TypeError, ConfigError)):
            build(name, threshold=0.4)


@pytest.mark.parametrize("name", NAMES)
def test_the_cost_penalty_check_follows_cost_aware(name):
    if capabilities(name).cost_aware:
        assert check_cost_penalty(2.0, name) == 2.0
    else:
        with pytest.raises(ConfigError, match="applies to the planners"):
            check_cost_penalty(2.0, name)


def test_lists_are_the_names_with_a_capability_in_registry_order():
    for field in FIELDS:
        assert planners_with(field) == [n for n in NAMES if getattr(capabilities(n), field)]
    assert planners_with("region_rule") == ["cprpn", "auto", "cprpn-rrtstar", "cprpn-hybrid", "cprpn-rs-rrtstar"]
    assert set(planners_with("weighted")) == {"astar", "hybrid-astar", "cprpn-hybrid"}
    assert set(planners_with("cost_aware")) == {"astar", "auto", "cprpn", "cprpn-rrtstar"}
    assert set(planners_with("protocols")) == {"rrtstar", "informed-rrtstar", "rrtstar-masked",
                                               "informed-rrtstar-masked", "rs-rrtstar", "rs-bitstar",
                                               "rs-rrtstar-masked"}
    with pytest.raises(ValueError, match="unknown capability"):
        planners_with("fast")
    with pytest.raises(ConfigError, match="unknown planner"):
        capabilities("nope")
    assert set(COMPOSED) <= set(PLANNERS) and all(inner in PLANNERS for *_, inner in COMPOSED.values())


def test_asking_about_one_planner_imports_its_modules_only():
    code = ("import sys; from cprpn.planning.registry import capabilities; "
            "capabilities('astar'); capabilities('anyangle'); capabilities('hybrid-astar'); "
            "print(sorted(m for m in ('torch', 'ompl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_no_list_of_planner_names_is_left_in_the_sources():
    """The capabilities are the one place: no name tuple, module-path or name test survives
    (the registry's own tables map names to classes and parts only)."""
    hits = [f"{path.relative_to(SRC)}: {word}" for path in sorted(SRC.rglob("*.py"))
            for word in REMOVED if word in path.read_text(encoding="utf-8")]
    assert not hits, hits
    import cprpn.planning.registry as registry

    names = set(NAMES)
    lists = [k for k, v in vars(registry).items()
             if isinstance(v, (tuple, list, set, frozenset)) and v and all(x in names for x in v)]
    assert not lists, lists
