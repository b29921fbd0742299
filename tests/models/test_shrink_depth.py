"""shrink_depth: a trained deeper network seeds a shallower one of the same widths."""
import pytest
import torch

from cprpn.errors import ConfigError
from cprpn.models import CONFIGS, CPRPN
from cprpn.models.checkpoint import shrink_depth

DEEP = CONFIGS["tiny"].replace(depths=(2, 2, 2, 2), stage_types=("ND", "ND", "ND", "DD"), drop_path=0.0)
SHALLOW = DEEP.replace(depths=(1, 1, 2, 1), stage_types=("N", "D", "ND", "D"), offset_strides=(2, 1, 1, 1))


def _silence(block) -> None:
    """Make a transformer block the identity: every residual branch ends in zeros."""
    with torch.no_grad():
        for conv in (block.lpu, block.ffn.fc2):
            conv.weight.zero_()
            conv.bias.zero_()
        out = getattr(block.attn, "proj", None) or block.attn.proj_out
        out.weight.zero_()
        out.bias.zero_()


def test_blocks_are_matched_from_the_end_of_each_stage_by_kind():
    torch.manual_seed(0)
    deep, shallow = CPRPN(DEEP).eval(), CPRPN(SHALLOW).eval()
    shrink_depth(shallow, deep)
    sd, ss = deep.state_dict(), shallow.state_dict()
    # stage 1: N <- block 0 (the only N); stage 2: D <- block 1; stage 3: N, D <- 0, 1; stage 4: D <- 1
    for s, j, i in [(0, 0, 0), (1, 0, 1), (2, 0, 0), (2, 1, 1), (3, 0, 1)]:
        for k, v in ss.items():
            if k.startswith(f"encoder.stages.{s}.{j}."):
                assert torch.equal(v, sd[f"encoder.stages.{s}.{i}." + k[len(f"encoder.stages.{s}.{j}."):]]), k
    assert torch.equal(ss["decoder.head.weight"], sd["decoder.head.weight"])
    assert torch.equal(ss["encoder.stem.0.weight"], sd["encoder.stem.0.weight"])


def test_dropping_identity_blocks_keeps_the_function():
    torch.manual_seed(1)
    deep, shallow = CPRPN(DEEP).eval(), CPRPN(SHALLOW.replace(offset_strides=DEEP.offset_strides)).eval()
    for s, i in [(0, 1), (1, 0), (3, 0)]:  # the blocks the shallow model leaves out
        _silence(deep.encoder.stages[s][i])
    shrink_depth(shallow, deep)
    x = torch.randn(1, DEEP.in_chans, 64, 64)
    with torch.no_grad():
        assert torch.allclose(deep(x), shallow(x), atol=1e-5)


def test_other_differences_are_refused():
    deep = CPRPN(DEEP)
    with pytest.raises(ConfigError, match="differ in"):
        shrink_depth(CPRPN(SHALLOW.replace(mlp_ratio=2.0)), deep)
    with pytest.raises(ConfigError, match="no source block"):
        shrink_depth(CPRPN(SHALLOW.replace(stage_types=("N", "D", "ND", "N"))), deep)
