"""Batched network forwards (issue 22, item 3): concurrent inputs of one shape share one forward
and each caller gets its own row; other shapes are not mixed in; a failure reaches every caller;
the batch size and wait are recorded per thread; the results equal unbatched forwards."""
import threading

import numpy as np
import pytest

from cprpn.planning.batching import ForwardBatcher


def _run_all(batcher, inputs):
    out, sizes = [None] * len(inputs), [None] * len(inputs)
    barrier = threading.Barrier(len(inputs))

    def one(i):
        barrier.wait()
        try:
            out[i] = batcher(inputs[i])
        except ValueError as e:
            out[i] = e
        sizes[i] = batcher.last()

    threads = [threading.Thread(target=one, args=(i,)) for i in range(len(inputs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    return out, sizes


def test_concurrent_inputs_share_one_forward_and_get_their_own_rows():
    calls = []

    def run(batch):
        calls.append(batch.shape)
        return batch.sum(axis=1)  # (B, C, h, w) -> (B, h, w)

    b = ForwardBatcher(run, window_s=0.5, max_batch=4)
    rng = np.random.default_rng(0)
    xs = [rng.random((2, 5, 6), dtype=np.float32) for _ in range(4)] + [rng.random((2, 7, 6), dtype=np.float32)]
    out, sizes = _run_all(b, xs)
    for x, y in zip(xs, out):
        assert np.array_equal(y, x.sum(axis=0))
    assert sorted(s[0] for s in calls) == [1, 4]  # the 4 same-shaped ones together, the other alone
    assert sorted(s["size"] for s in sizes) == [1, 4, 4, 4, 4]
    assert all(0.0 <= s["wait_s"] <= 0.6 for s in sizes)


def test_a_failed_forward_reaches_every_caller_and_the_batcher_goes_on():
    def run(batch):
        if batch.shape[0] > 1:
            raise ValueError("boom")
        return batch[:, 0]

    b = ForwardBatcher(run, window_s=0.5, max_batch=3)
    out, _ = _run_all(b, [np.ones((1, 2, 2), np.float32)] * 3)
    assert all(isinstance(o, ValueError) for o in out)
    assert np.array_equal(b(np.zeros((1, 2, 2), np.float32)), np.zeros((2, 2)))  # alone: fine
    assert b.last()["size"] == 1


def test_a_predictor_batches_its_forwards(tiny_ckpt):
    from cprpn.maps.forest import random_forest
    from cprpn.planning.predictor import Predictor
    from cprpn.planning.problem import Problem

    grid = random_forest(0, "sparse", size_px=96)
    free = grid.free
    pts = np.argwhere(free)
    pr = Problem(free, tuple(map(float, pts[0][::-1])), tuple(map(float, pts[-1][::-1])), resolution=grid.resolution)
    p = Predictor(tiny_ckpt, backend="inference_mode")
    view = p.view(pr)
    alone = p.forward(view)
    assert p.last_batch() is None
    p.enable_batching(0.3, 4)
    out, sizes = _run_all(p.batcher, [p.encode(view)] * 3)
    for o in out:
        assert np.allclose(o, alone, atol=1e-5)
    assert {s["size"] for s in sizes} == {3}
    assert np.allclose(p.forward(view), alone, atol=1e-5) and p.last_batch()["size"] == 1


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        ForwardBatcher(lambda b: b, window_s=-1)
    with pytest.raises(ValueError):
        ForwardBatcher(lambda b: b, max_batch=0)
