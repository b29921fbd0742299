"""CE, connectivity-aware and topological losses, and the composite loss' cadence."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from cprpn.errors import ConfigError
from cprpn.losses import (CompositeLoss, _bottleneck, ce_loss, connectivity_loss,
                          neighbourhood_mean, topological_loss)

H = W = 32


def _corridor_target() -> torch.Tensor:
    t = torch.zeros(1, H, W, dtype=torch.long)
    t[0, 14:18, 2:30] = 1  # one horizontal corridor
    return t


def _soft(t: torch.Tensor, hi: float = 0.95, lo: float = 0.05) -> torch.Tensor:
    return t.float() * (hi - lo) + lo


# --- cross-entropy --------------------------------------------------------------------------

def test_ce_matches_torch_and_normalises_by_pixels():
    torch.manual_seed(0)
    logits = torch.randn(2, 2, 8, 8)
    target = (torch.rand(2, 8, 8) > 0.8).long()
    assert torch.allclose(ce_loss(logits, target), F.cross_entropy(logits, target))
    w = [1.0, 4.0]
    per_px = F.cross_entropy(logits, target, reduction="none")
    expected = (per_px * torch.tensor(w)[target]).mean()  # 1/HW, not 1/sum(weights)
    assert torch.allclose(ce_loss(logits, target, w), expected)
    with pytest.raises(ConfigError):
        ce_loss(logits, target[:, :4])
    with pytest.raises(ConfigError):
        ce_loss(logits, target, [1.0, 2.0, 3.0])


# --- connectivity-aware loss ----------------------------------------------------------------

def test_neighbourhood_mean_excludes_centre_and_counts_valid_neighbours():
    p = torch.zeros(1, 5, 5)
    p[0, 2, 2] = 1.0
    n = neighbourhood_mean(p)
    assert n[0, 2, 2] == 0.0  # a lone pixel gets no support from itself
    assert n[0, 1, 1] == pytest.approx(1 / 8)
    ones = torch.ones(1, 5, 5)
    assert torch.allclose(neighbourhood_mean(ones), ones)  # borders: only in-map neighbours
    free = torch.ones(1, 5, 5, dtype=torch.bool)
    free[0, :, 0] = False
    nf = neighbourhood_mean(ones * free, free)
    assert torch.allclose(nf[0, :, 1:], torch.ones(5, 4))  # obstacles are not counted as 0


def test_speckles_score_worse_than_the_same_mass_in_a_blob():
    speckle = torch.zeros(1, H, W)
    for k in range(9):  # nine isolated pixels, far apart
        speckle[0, 3 + 3 * (k // 3) * 3, 3 + 3 * (k % 3) * 3] = 1.0
    blob = torch.zeros(1, H, W)
    blob[0, 10:13, 10:13] = 1.0
    assert speckle.sum() == blob.sum() == 9
    l_speckle = connectivity_loss(speckle).item()
    l_blob = connectivity_loss(blob).item()
    assert l_speckle > l_blob + 3.0 / (H * W)  # the blob earns clearly more reward
    assert -1.0 <= l_blob < l_speckle <= 0.0


def test_conn_pushes_a_gap_up_and_background_barely():
    p = _soft(_corridor_target()).requires_grad_(True)
    with torch.no_grad():
        p[0, 14:18, 15] = 0.1  # a gap across the corridor
    connectivity_loss(p).backward()
    g = p.grad[0] * H * W  # per-pixel gradient in units of 1/HW (CE's scale)
    assert g[15, 15] < -0.5  # strong push to fill the gap
    assert -0.15 < g[2, 2] < 0  # far background: weak push, below CE's >= 1


def test_conn_ignores_obstacles():
    t = _corridor_target()
    free = torch.ones(1, H, W, dtype=torch.bool)
    free[0, :8] = False
    p = _soft(t)
    p2 = p.clone()
    p2[0, :8] = 1.0  # corridor claimed inside obstacles: no reward for it
    assert torch.allclose(connectivity_loss(p, free=free), connectivity_loss(p2, free=free))
    assert connectivity_loss(p2) < connectivity_loss(p)  # without the mask it would be rewarded
    with pytest.raises(ConfigError):
        connectivity_loss(p, tau=0)


# --- topological loss -----------------------------------------------------------------------

@pytest.mark.parametrize("metric", ["bottleneck", "wasserstein", "hausdorff"])
def test_topo_zero_for_matching_topology(metric):
    t = _corridor_target()
    assert topological_loss(t.float(), t, metric=metric).item() == pytest.approx(0.0, abs=1e-7)
    assert topological_loss(_soft(t), t, metric=metric).item() < 0.06


def _broken() -> torch.Tensor:
    p = _soft(_corridor_target())
    p[0, :, 10:12] = 0.05  # corridor cut into two pieces
    p[0, :, 20:22] = 0.05  # ... and three
    return p


@pytest.mark.parametrize("metric", ["bottleneck", "wasserstein"])
def test_topo_larger_for_broken_corridor(metric):
    t = _corridor_target()
    intact = topological_loss(_soft(t), t, metric=metric).item()
    broken = topological_loss(_broken(), t, metric=metric).item()
    assert broken > intact + 0.3


def test_hausdorff_is_blind_to_fragments_which_is_why_it_is_not_the_default():
    t = _corridor_target()
    intact = topological_loss(_soft(t), t, metric="hausdorff").item()
    broken = topological_loss(_broken(), t, metric="hausdorff").item()
    assert broken == pytest.approx(intact)  # every fragment lies near the one GT point
    spurious = _soft(t)
    spurious[0, 3:6, 3:6] = 0.6  # a faint spurious blob is seen, though
    assert topological_loss(spurious, t, metric="hausdorff").item() > intact + 0.1


@pytest.mark.parametrize("metric", ["bottleneck", "wasserstein"])
def test_gradient_step_on_broken_prediction_reduces_topo_loss(metric):
    t = _corridor_target()
    p = _soft(t)
    p[0, 14:18, 12] = 0.2  # a one-pixel-wide fade across the corridor (above the background)
    logit = torch.logit(p).requires_grad_(True)
    loss0 = topological_loss(torch.sigmoid(logit), t, metric=metric)
    loss0.backward()
    gap_grad = logit.grad[0, 14:18, 12]
    assert (gap_grad <= 0).all() and (gap_grad < 0).any()  # raise the gap's probability
    with torch.no_grad():
        logit -= 3.0 * logit.grad / logit.grad.abs().max()  # at most 3 logits per pixel
    loss1 = topological_loss(torch.sigmoid(logit), t, metric=metric)
    assert loss0.item() > 0.25
    assert loss1.item() < 0.3 * loss0.item()  # the step bridged the gap


def test_topo_free_mask_breaks_corridors_through_obstacles():
    t = _corridor_target()
    free = torch.ones(1, H, W, dtype=torch.bool)
    free[0, :, 15] = False  # a wall across the corridor
    p = _soft(t)  # the prediction ignores the wall
    gt_masked = t * free
    assert topological_loss(p, gt_masked).item() > 0.3  # without the mask: looks like 1 piece
    assert topological_loss(p, gt_masked, free).item() < 0.06  # both are 2 pieces in free space


def test_topo_connectivity_4_vs_8():
    t = torch.zeros(1, 8, 8, dtype=torch.long)
    t[0, 0:4, 0:4] = 1
    t[0, 4:8, 4:8] = 1  # two squares touching at a corner
    one = torch.zeros(1, 8, 8)
    one[0, 0:4, 0:4] = 1
    one[0, 4:8, 4:8] = 1
    one[0, 4, 3] = 1  # a predicted bridge: one component under either rule
    assert topological_loss(one, t, connectivity=4).item() > 0.4  # GT has 2 pieces (4-conn)
    assert topological_loss(one, t, connectivity=8).item() == pytest.approx(0.0, abs=1e-7)


def test_topo_downsample_and_bad_arguments():
    t = _corridor_target()
    assert topological_loss(_soft(t), t, downsample=4).item() < 0.06
    narrow = _soft(t)
    narrow[0, :, 13] = 0.05  # a one-pixel gap: max-pooling by 4 closes it (documented)
    assert topological_loss(narrow, t).item() > 0.3
    assert topological_loss(narrow, t, downsample=4).item() < 0.06
    for kw in ({"metric": "l2"}, {"connectivity": 6}, {"downsample": 0}):
        with pytest.raises(ConfigError):
            topological_loss(_soft(t), t, **kw)
    with pytest.raises(ConfigError):
        topological_loss(_soft(t)[0], t[0])


def _brute_bottleneck(pred: np.ndarray, m: int) -> float:
    """Bottleneck distance by enumerating every matching of the diagonal-augmented diagrams."""
    n = len(pred)
    gt = np.tile([1.0, 0.0], (m, 1))
    size = n + m
    cost = np.zeros((size, size))  # rows: pred + GT's diagonal copies; cols: GT + pred's copies
    for i in range(n):
        for j in range(m):
            cost[i, j] = np.abs(pred[i] - gt[j]).max()
        cost[i, m:] = np.inf
        cost[i, m + i] = abs(pred[i, 0] - pred[i, 1]) / 2
    for j in range(m):
        cost[n + j, :m] = np.inf
        cost[n + j, j] = 0.5
        cost[n + j, m:] = 0.0
    return min(max((cost[r, c] for r, c in enumerate(perm)), default=0.0)
               for perm in itertools.permutations(range(size)))


def test_bottleneck_is_exact_against_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(60):
        n, m = int(rng.integers(0, 5)), int(rng.integers(0, 3))
        b = rng.random(n)
        d = b * rng.random(n)  # superlevel: death <= birth
        pred = np.stack([b, d], 1)
        got = _bottleneck(torch.tensor(pred), torch.tensor([[1.0, 0.0]]).expand(m, 2)).item()
        assert got == pytest.approx(_brute_bottleneck(pred, m), abs=1e-12)


# --- composite loss -------------------------------------------------------------------------

def test_composite_topo_cadence_and_parts():
    torch.manual_seed(0)
    t = _corridor_target().repeat(2, 1, 1)
    logits = torch.randn(2, 2, H, W, requires_grad=True)
    loss = CompositeLoss(topo_every=3)
    steps_with_topo = [s for s in range(9) if "topo" in loss(logits, t, step=s)[1]]
    assert steps_with_topo == [0, 3, 6]
    total, parts = loss(logits, t, step=3)
    assert total.item() == pytest.approx(parts["ce"] + 1.0 * parts["conn"] + 0.05 * parts["topo"],
                                         rel=1e-5)
    assert parts["total"] == pytest.approx(total.item())
    total.backward()
    assert logits.grad.abs().sum() > 0
    ce_only = CompositeLoss(use_conn=False, use_topo=False)
    total, parts = ce_only(logits, t, step=0)
    assert set(parts) == {"ce", "total"}
    assert total.item() == pytest.approx(ce_loss(logits, t).item())
    with pytest.raises(ConfigError):
        CompositeLoss(topo_every=0)


def test_composite_masks_free_space():
    t = _corridor_target()
    free = torch.ones(1, H, W, dtype=torch.bool)
    free[0, :6] = False
    logits = torch.zeros(1, 2, H, W)
    logits[0, 1, :6] = 8.0  # confident corridor inside obstacles
    _, with_mask = CompositeLoss()(logits, t, step=1, free=free)
    _, without = CompositeLoss(mask_free=False)(logits, t, step=1, free=free)
    assert with_mask["conn"] > without["conn"]  # the obstacle "corridor" earns nothing
