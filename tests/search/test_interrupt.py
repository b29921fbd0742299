"""Exact searches honour a stop callback and an expansion cap, at no cost when not asked."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.maps.forest import random_forest
from cprpn.search.anyangle import theta_star
from cprpn.search.astar import STOP_CHECK_EXPANSIONS, astar

FREE = random_forest(3, size_px=480).inflate(0.1).free
START, GOAL = (5.0, 5.0), (470.0, 468.0)
SEARCHES = [astar, theta_star]


@pytest.mark.parametrize("search", SEARCHES)
def test_stop_between_chunks_and_resume_is_exact(search):
    full = search(FREE, START, GOAL)
    assert full.found and not full.stopped and full.expanded > 2 * STOP_CHECK_EXPANSIONS
    calls = []

    def never() -> bool:
        calls.append(1)
        return False
    chunked = search(FREE, START, GOAL, should_stop=never)
    assert np.array_equal(chunked.path, full.path) and chunked.length == full.length
    assert chunked.expanded == full.expanded and not chunked.stopped
    assert len(calls) == (full.expanded - 1) // STOP_CHECK_EXPANSIONS  # between chunks only
    stopped = search(FREE, START, GOAL, should_stop=lambda: True)
    assert stopped.stopped and not stopped.found and stopped.expanded == STOP_CHECK_EXPANSIONS
    assert len(stopped.path) == 0 and stopped.length == np.inf


@pytest.mark.parametrize("search", SEARCHES)
def test_expansion_cap(search):
    capped = search(FREE, START, GOAL, max_expansions=100)
    assert capped.stopped and not capped.found and capped.expanded == 100
    roomy = search(FREE, START, GOAL, max_expansions=10 ** 9)
    assert roomy.found and not roomy.stopped
    with pytest.raises(ConfigError):
        search(FREE, START, GOAL, max_expansions=0)


def test_search_finished_in_one_chunk_never_asks_and_no_path_is_not_stopped():
    free = np.ones((20, 20), bool)
    res = astar(free, (0, 0), (19, 19), should_stop=lambda: pytest.fail("asked"))
    assert res.found and not res.stopped
    free[:, 10] = False
    res = theta_star(free, (0, 0), (19, 19), should_stop=lambda: False)
    assert not res.found and not res.stopped  # a proof of no path, not an interruption
