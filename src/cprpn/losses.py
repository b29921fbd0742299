"""The composite loss of CP-RPN: L = CE + lambda_conn * L_conn + lambda_topo * L_topo (Sec. III-C).

Every term is a mean over pixels (or over samples for L_topo), so the paper's weights
(lambda_conn = 1.0, lambda_topo = 0.05, L_topo every 10 batches) keep their meaning here.

Class 1 of the logits is the corridor ("free space" in the paper's wording); ``prob`` below is the
corridor probability softmax(logits)[:, 1].
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import cripser
import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from torch import nn

from cprpn.errors import ConfigError

# Product of two probabilities both exactly at the 0.5 decision threshold (see connectivity_loss).
_AGREEMENT_OFFSET = 0.25


def _check_maps(name: str, t: torch.Tensor) -> None:
    if t.ndim != 3:
        raise ConfigError(f"{name} must be a (B, H, W) tensor, got shape {tuple(t.shape)}")


def ce_loss(logits: torch.Tensor, target: torch.Tensor,
            class_weight: torch.Tensor | list[float] | None = None) -> torch.Tensor:
    """Pixel-wise cross-entropy, normalised by the number of pixels as in the paper (1/HW).

    With ``class_weight`` the per-pixel terms are weighted but still divided by the pixel count
    (not by the sum of weights, as torch's weighted mean would), so the weight changes the balance
    between classes without changing the loss scale relative to L_conn.
    logits (B, 2, H, W), target (B, H, W) int64 in {0, 1}.
    """
    if logits.ndim != 4 or target.shape != (logits.shape[0],) + tuple(logits.shape[2:]):
        raise ConfigError(f"logits (B, C, H, W) and target (B, H, W) do not match: "
                          f"{tuple(logits.shape)} vs {tuple(target.shape)}")
    w = None
    if class_weight is not None:
        w = torch.as_tensor(class_weight, dtype=logits.dtype, device=logits.device)
        if w.shape != (logits.shape[1],):
            raise ConfigError(f"class_weight needs {logits.shape[1]} values, got {tuple(w.shape)}")
    return F.cross_entropy(logits, target, weight=w, reduction="none").mean()


def neighbourhood_mean(prob: torch.Tensor, free: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of the 8 neighbours of every pixel (3 x 3 window without its centre): N(p) in L_conn.

    Only neighbours inside the map (and inside ``free`` when given) count, so a corridor running
    along a wall or the map border is not seen as isolated. prob (B, H, W) -> (B, H, W).
    """
    kernel = torch.ones(1, 1, 3, 3, dtype=prob.dtype, device=prob.device)
    kernel[0, 0, 1, 1] = 0.0
    valid = torch.ones_like(prob) if free is None else free.to(prob.dtype)
    total = F.conv2d((prob * valid)[:, None], kernel, padding=1)[:, 0]
    count = F.conv2d(valid[:, None], kernel, padding=1)[:, 0]
    return total / count.clamp_min(1.0)


def connectivity_loss(prob: torch.Tensor, tau: float = 0.1,
                      free: torch.Tensor | None = None) -> torch.Tensor:
    """Connectivity-aware loss L_conn = -(1/HW) sum_ij p_ij * sigmoid(corr(p_ij, N(p_ij)) / tau).

    How corr() is read. The paper only says it is "the local correlation between a pixel and its
    adjacent region". We take the local (uncentred) cross-correlation of the map with its 3 x 3
    neighbourhood mean, p * N(p), and centre it at the decision threshold:
    ``corr = p * N(p) - 0.5 * 0.5``. The weight sigmoid(corr / tau) is then above 1/2 exactly when
    the pixel and its neighbourhood are jointly more corridor than the threshold, so
      - a pixel inside a coherent blob (p = N = 1) earns weight sigmoid(7.5) ~ 1 (tau = 0.1);
      - an isolated speckle (p = 1, N = 0) earns only sigmoid(-2.5) ~ 0.08, i.e. it is penalised
        relative to the same mass placed in a blob, and a low pixel in a high neighbourhood (a gap)
        gets a strong gradient to fill it;
      - a background pixel (p = 0) among background gets a push of only ~0.08 / HW towards the
        corridor, well below cross-entropy's >= 1 / HW the other way. An uncentred product (or a
        weight that is ~1 on background) would tie with CE there and bias every pixel upwards.
    Predicting corridor everywhere does minimise this term alone (to about -1), but because the
    push on background pixels is so weak, CE counterbalances it everywhere except at corridor
    boundaries, where it acts as smoothing. With ``free`` the sum runs over free pixels only and
    obstacle pixels give no support to their neighbours (ground truth is corridor ∩ free).
    The neighbourhood excludes the centre pixel so a speckle cannot support itself.
    prob (B, H, W) corridor probability; returns a scalar in [-1, 0].
    """
    _check_maps("prob", prob)
    if tau <= 0:
        raise ConfigError(f"conn tau must be > 0, got {tau}")
    if free is not None:
        free = free.to(dtype=prob.dtype, device=prob.device)
        p = prob * free
    else:
        p = prob
    nbr = neighbourhood_mean(p, free)
    weight = torch.sigmoid((p * nbr - _AGREEMENT_OFFSET) / tau)
    h, w = prob.shape[-2:]
    return -(p * weight).sum(dim=(1, 2)).mean() / (h * w)


# --- Topological continuity loss ---------------------------------------------------------------

def _diagram0(values: np.ndarray, connectivity: int) -> np.ndarray:
    """0-dim persistence of the superlevel filtration of ``values`` (H, W).

    Returns rows (birth_row, birth_col, death_row, death_col) as ints, death = -1 for the
    essential class. cripser computes sublevel persistence, so it is run on -values; its
    coordinates are array indices [row, col]. computePH (V-construction: pixels are vertices,
    4-neighbour edges) gives 4-connectivity, the exact no-corner-cutting rule the connectivity
    metric uses; computePH_T (T-construction) gives 8-connectivity.
    """
    fn = cripser.computePH if connectivity == 4 else cripser.computePH_T
    ph = fn(np.ascontiguousarray(-values, dtype=np.float64), maxdim=0)
    ph = ph[ph[:, 0] == 0]
    rows = np.empty((len(ph), 4), dtype=np.int64)
    rows[:, 0:2] = ph[:, 3:5]
    essential = ph[:, 2] >= np.finfo(np.float64).max / 2
    rows[:, 2:4] = np.where(essential[:, None], -1, ph[:, 6:8])
    return rows


def _mask_components(mask: np.ndarray, connectivity: int) -> int:
    """Number of points of a {0, 1} mask's diagram, all at (birth 1, death 0).

    Under the superlevel filtration every connected component of the 1s is born at 1 and dies at
    0 (the essential one too, once clipped to the map minimum), so labelling gives the diagram
    exactly, ~50x faster than persistence at 480 x 480. A mask of all 1s has one class of zero
    persistence, i.e. no points."""
    if mask.all():
        return 0
    structure = ndimage.generate_binary_structure(2, 1 if connectivity == 4 else 2)
    return int(ndimage.label(mask, structure=structure)[1])


def _points(p: torch.Tensor, rows: np.ndarray) -> torch.Tensor:
    """(birth, death) probability values of diagram rows, gathered from ``p`` so autograd reaches
    the birth/death pixels. The essential class never dies; its death is clipped to the map's
    minimum (where the superlevel filtration ends), gathered at the argmin pixel."""
    idx = torch.as_tensor(rows, device=p.device)
    birth = p[idx[:, 0], idx[:, 1]]
    flat_min = torch.argmin(p.detach()).item()
    r_min, c_min = divmod(flat_min, p.shape[1])
    dr = torch.where(idx[:, 2] < 0, r_min, idx[:, 2])
    dc = torch.where(idx[:, 3] < 0, c_min, idx[:, 3])
    death = p[dr, dc]
    return torch.stack([birth, death], dim=1)  # (n, 2)


def _bottleneck(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Bottleneck distance (L-infinity) between a predicted diagram and the ground truth's, whose
    points all sit at (1, 0) (a binary mask): min over one-to-one matchings (points may go to the
    diagonal) of the largest cost.

    Like the paper's Hausdorff distance it is at most 1 and pushes one critical pair per sample, so
    lambda_topo = 0.05 keeps the paper's scale; unlike it, the matching is one-to-one, so an extra
    fragment cannot hide next to the ground-truth point and must pay its distance to the
    diagonal. Exact: with identical ground-truth points, a threshold t is achievable iff every
    predicted point farther than t from the diagonal is within t of (1, 0), there are at most m of
    them, and (for t < 1/2, the ground truth's own diagonal cost) at least m points lie within t
    of (1, 0); the smallest achievable t is found by bisection over the candidate costs.
    """
    m = len(gt)
    pn = pred.detach().cpu().double().numpy()
    to_gt = np.maximum(np.abs(1.0 - pn[:, 0]), np.abs(pn[:, 1]))  # (n,) L-inf to (1, 0)
    to_diag = np.abs(pn[:, 0] - pn[:, 1]) / 2  # (n,)
    cands = np.unique(np.concatenate([to_gt, to_diag, [0.0, 0.5 if m else 0.0]]))

    def feasible(t: float) -> bool:
        forced = to_diag > t
        k = int(forced.sum())
        if k > m or not np.all(to_gt[forced] <= t):
            return False
        return t >= 0.5 or int(np.count_nonzero(to_gt <= t)) >= m

    lo, hi = 0, len(cands) - 1  # feasible(cands[-1]) always holds
    while lo < hi:
        mid = (lo + hi) // 2
        if feasible(float(cands[mid])):
            hi = mid
        else:
            lo = mid + 1
    t = float(cands[lo])
    # The bottleneck equals one point's cost: gather it so the gradient reaches its pixels.
    hit = np.flatnonzero(to_diag == t)
    if len(hit):
        i = int(hit[0])
        return (pred[i, 0] - pred[i, 1]).abs() / 2
    hit = np.flatnonzero(to_gt == t)
    if len(hit):
        i = int(hit[0])
        return torch.maximum((1.0 - pred[i, 0]).abs(), pred[i, 1].abs())
    return pred.new_tensor(t)  # 0 or the ground truth's own 1/2: no predicted point to move


def _wasserstein(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Squared-L2 optimal partial matching of two diagrams (points may go to the diagonal).

    cost = sum over matched pairs of |P - G|^2 + sum over unmatched points of their squared
    distance to the diagonal, (b - d)^2 / 2. The matching is one-to-one, so an extra predicted
    component (a corridor broken into pieces, a spurious blob) must be sent to the diagonal and is
    paid for in full. The ground-truth diagram has few points (m), so the exact assignment is an
    m x (n + m) problem even when the prediction has thousands of noise points.
    """
    diag_p = (pred[:, 0] - pred[:, 1]) ** 2 / 2  # (n,)
    diag_g = (gt[:, 0] - gt[:, 1]) ** 2 / 2  # (m,)
    base = diag_p.sum()
    if len(gt) == 0:
        return base
    pair = ((gt[:, None, :] - pred[None, :, :]) ** 2).sum(-1) - diag_p[None, :]  # (m, n)
    m = len(gt)
    big = torch.full((m, m), float("inf"), dtype=pred.dtype, device=pred.device)
    big[range(m), range(m)] = diag_g
    cost = torch.cat([pair, big], dim=1)  # (m, n + m)
    rows, cols = linear_sum_assignment(cost.detach().cpu().numpy())
    return base + cost[torch.as_tensor(rows), torch.as_tensor(cols)].sum()


def _hausdorff(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Paper-literal Hausdorff distance (L-infinity) between diagrams, each point also allowed to
    sit at its diagonal projection. Not a matching: several predicted fragments can all lie near
    the one ground-truth point, so it does not see a corridor broken into pieces."""
    def to_diag(a: torch.Tensor) -> torch.Tensor:
        return (a[:, 0] - a[:, 1]).abs() / 2

    def directed(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        if len(a) == 0:
            return torch.zeros((), dtype=pred.dtype, device=pred.device)
        d = to_diag(a)
        if len(b):
            d = torch.minimum(d, (a[:, None, :] - b[None, :, :]).abs().amax(-1).amin(1))
        return d.max()

    return torch.maximum(directed(pred, gt), directed(gt, pred))


_METRICS = {"bottleneck": _bottleneck, "wasserstein": _wasserstein, "hausdorff": _hausdorff}


def topological_loss(prob: torch.Tensor, target: torch.Tensor, free: torch.Tensor | None = None,
                     downsample: int = 1, connectivity: int = 4,
                     metric: str = "bottleneck", min_persistence: float = 1e-4) -> torch.Tensor:
    """Topological continuity loss: mean over the batch of a distance between the 0-dim
    persistence diagrams of the predicted corridor probability and of the ground truth.

    prob (B, H, W) float, target (B, H, W) corridor mask ({0, 1}; binarised at 0.5).
    Superlevel filtration (components are born at probability maxima and die where they merge);
    gradients flow through the probability at the birth and death pixels. ``metric``:
      - "bottleneck" (default): one-to-one matching, largest cost; bounded by 1 like the paper's
        Hausdorff distance, so lambda_topo = 0.05 keeps its meaning, but it sees fragments;
      - "wasserstein": squared-L2 optimal matching summed over all points (Hu et al. 2019, which
        the paper cites); it pushes every defect at once but grows with the number of noise
        maxima (hundreds at initialisation at 480 x 480, gradient norm ~200x CE's), so it needs a
        much smaller lambda_topo;
      - "hausdorff": the paper's wording; blind to fragmentation (see ``_hausdorff``).
    With ``free`` the prediction is zeroed on obstacles first,
    so a corridor that only "connects" through an obstacle counts as broken. ``downsample`` > 1
    max-pools both maps first (faster; can close gaps narrower than the factor, so the default is
    full resolution, which costs ~30-45 ms per 480 x 480 sample on this machine).
    Predicted points with persistence below ``min_persistence`` are dropped (they cost nothing).
    """
    _check_maps("prob", prob)
    if target.shape != prob.shape:
        raise ConfigError(f"target shape {tuple(target.shape)} != prob shape {tuple(prob.shape)}")
    if connectivity not in (4, 8):
        raise ConfigError(f"topo connectivity must be 4 or 8, got {connectivity}")
    if metric not in _METRICS:
        raise ConfigError(f"topo metric must be one of {', '.join(_METRICS)}, got {metric!r}")
    if downsample < 1:
        raise ConfigError(f"topo downsample must be >= 1, got {downsample}")
    p_all = prob if free is None else prob * free.to(dtype=prob.dtype, device=prob.device)
    t_all = (target > 0.5).to(dtype=prob.dtype)
    if free is not None:
        t_all = t_all * free.to(dtype=prob.dtype, device=prob.device)
    if downsample > 1:
        p_all = F.max_pool2d(p_all[:, None], downsample, ceil_mode=True)[:, 0]
        t_all = F.max_pool2d(t_all[:, None], downsample, ceil_mode=True)[:, 0]
    # Persistence runs on the CPU in float64; the gather stays on prob's device. cripser releases
    # the GIL, so the samples of a batch run on as many threads as torch may use.
    p_np = p_all.detach().to("cpu", torch.float64).numpy()
    t_np = t_all.detach().cpu().numpy() > 0.5
    n_threads = max(1, min(len(p_np), torch.get_num_threads()))
    with ThreadPoolExecutor(n_threads) as pool:
        pred_rows = list(pool.map(lambda v: _diagram0(v, connectivity), p_np))
    dist = _METRICS[metric]
    total = prob.new_zeros(())
    for b in range(prob.shape[0]):
        pred = _points(p_all[b], pred_rows[b])
        pred = pred[(pred[:, 0] - pred[:, 1]).detach() > min_persistence]
        m = _mask_components(t_np[b], connectivity)
        gt = prob.new_tensor([[1.0, 0.0]]).expand(m, 2)
        total = total + dist(pred, gt)
    return total / prob.shape[0]


def distill_loss(logits: torch.Tensor, teacher_logits: torch.Tensor,
                 temperature: float = 1.0) -> torch.Tensor:
    """Per-pixel KL(teacher || student) of the T-softened class distributions, times T^2 (so the
    gradient's scale does not shrink with T), mean over pixels. (B, C, H, W) logits, same shape."""
    if logits.shape != teacher_logits.shape:
        raise ConfigError(f"student and teacher logits differ in shape: {tuple(logits.shape)} "
                          f"vs {tuple(teacher_logits.shape)}")
    t = float(temperature)
    log_p = torch.log_softmax(logits.float() / t, dim=1)
    log_q = torch.log_softmax(teacher_logits.float() / t, dim=1)
    return (log_q.exp() * (log_q - log_p)).sum(dim=1).mean() * (t * t)


class CompositeLoss(nn.Module):
    """L = CE + lambda_conn * L_conn + lambda_topo * L_topo (L_topo when step % topo_every == 0).

    ``forward`` returns the differentiable total and a dict of detached floats for logging
    (``ce``, ``conn``, ``topo`` (only on topo steps), ``total``). The switches serve the paper's
    ablation (Table III "w/o L_conn & L_topo").
    """

    def __init__(self, lambda_conn: float = 1.0, lambda_topo: float = 0.05, topo_every: int = 10,
                 use_conn: bool = True, use_topo: bool = True,
                 class_weight: list[float] | None = None, conn_tau: float = 0.1,
                 topo_downsample: int = 1, topo_connectivity: int = 4,
                 topo_metric: str = "bottleneck", mask_free: bool = True) -> None:
        super().__init__()
        if topo_every < 1:
            raise ConfigError(f"topo_every must be >= 1, got {topo_every}")
        if conn_tau <= 0:
            raise ConfigError(f"conn_tau must be > 0, got {conn_tau}")
        self.lambda_conn = float(lambda_conn)
        self.lambda_topo = float(lambda_topo)
        self.topo_every = int(topo_every)
        self.use_conn = bool(use_conn)
        self.use_topo = bool(use_topo)
        self.class_weight = None if class_weight is None else [float(v) for v in class_weight]
        self.conn_tau = float(conn_tau)
        self.topo_downsample = int(topo_downsample)
        self.topo_connectivity = int(topo_connectivity)
        self.topo_metric = topo_metric
        self.mask_free = bool(mask_free)

    def is_topo_step(self, step: int) -> bool:
        """Whether ``forward`` at this global step includes L_topo."""
        return self.use_topo and self.lambda_topo != 0 and step % self.topo_every == 0

    def forward(self, logits: torch.Tensor, target: torch.Tensor, step: int,
                free: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        free_mask = free if self.mask_free else None
        ce = ce_loss(logits, target, self.class_weight)
        total = ce
        parts: dict[str, float] = {"ce": float(ce.detach())}
        if self.use_conn or self.is_topo_step(step):
            # Losses on probabilities in float32 even under autocast.
            prob = torch.softmax(logits.float(), dim=1)[:, 1]  # (B, H, W)
        if self.use_conn:
            conn = connectivity_loss(prob, self.conn_tau, free_mask)
            total = total + self.lambda_conn * conn
            parts["conn"] = float(conn.detach())
        if self.is_topo_step(step):
            topo = topological_loss(prob, target, free_mask, self.topo_downsample,
                                    self.topo_connectivity, self.topo_metric)
            total = total + self.lambda_topo * topo
            parts["topo"] = float(topo.detach())
        parts["total"] = float(total.detach())
        return total, parts
