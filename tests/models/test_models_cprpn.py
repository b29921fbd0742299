"""The CP-RPN network: configs, shapes, gradients, ablations, inference backends."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.errors import ConfigError
from cprpn.models import CONFIGS, CPRPN, InferenceSession, ModelConfig, build_model
from cprpn.models.export import BACKENDS


@pytest.fixture(scope="module")
def tiny() -> CPRPN:
    torch.manual_seed(0)
    return build_model("tiny").eval()


def _input(b: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    free = (torch.rand(b, 1, h, w, generator=g) > 0.3).float()
    ctx = torch.zeros(b, 1, h, w)
    ctx[:, :, 2:6, 2:6] = -1.0
    ctx[:, :, -6:-2, -6:-2] = 1.0
    return torch.cat([free, ctx], dim=1)


@pytest.mark.parametrize("h,w", [(64, 64), (50, 70), (96, 96), (33, 31), (32, 97)])
def test_output_shape_any_size(tiny, h, w):
    with torch.no_grad():
        y = tiny(_input(2, h, w))
    assert y.shape == (2, 2, h, w)
    assert torch.isfinite(y).all()


def test_padding_is_obstacle_and_crop_is_exact(tiny):
    """A 50x70 map gives the same logits as the map padded by hand with zeros to 64x96."""
    x = _input(1, 50, 70)
    padded = torch.zeros(1, 2, 64, 96)
    padded[..., :50, :70] = x
    with torch.no_grad():
        torch.testing.assert_close(tiny(x), tiny(padded)[..., :50, :70])


def test_forward_features_strides(tiny):
    feats = tiny.forward_features(_input(1, 50, 70))
    assert [tuple(f.shape[1:]) for f in feats] == [
        (8, 16, 24), (16, 8, 12), (32, 4, 6), (64, 2, 3)]


def test_gradients_reach_every_parameter():
    torch.manual_seed(1)
    model = build_model("tiny").train()
    y = model(_input(2, 64, 64))
    (y * torch.randn_like(y)).sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("name", ["tiny-global", "tiny-bilinear"])
def test_ablation_configs_build_and_train(name):
    torch.manual_seed(2)
    model = build_model(name)
    y = model(_input(1, 64, 64))
    assert y.shape == (1, 2, 64, 64)
    y.square().mean().backward()
    assert all(p.grad is not None for p in model.parameters())


def test_ablation_switches_change_the_architecture():
    glob = build_model("tiny-global")
    kinds = {type(b.attn).__name__ for s in glob.encoder.stages for b in s}
    assert kinds == {"WindowAttention2d", "GlobalAttention2d"}
    dat = build_model("tiny")
    kinds = {type(b.attn).__name__ for s in dat.encoder.stages for b in s}
    assert kinds == {"NeighborhoodAttention2d", "DeformableAttention2d"}
    bil = build_model("tiny-bilinear")
    assert not any(isinstance(m, torch.nn.ConvTranspose2d) for m in bil.modules())
    assert sum(isinstance(m, torch.nn.ConvTranspose2d) for m in dat.modules()) == 5


def test_named_configs_match_the_design():
    cpu, paper = CONFIGS["cpu"], CONFIGS["paper"]
    assert (cpu.dims, cpu.depths, cpu.heads) == ((32, 64, 128, 256), (2, 2, 4, 2), (1, 2, 4, 8))
    assert (paper.dims, paper.depths, paper.heads) == (
        (64, 128, 256, 512), (2, 4, 18, 2), (2, 4, 8, 16))
    assert cpu.block_kinds() == [["N", "D"], ["N", "D"], ["N", "D", "N", "D"], ["D", "D"]]
    assert CONFIGS["cpu-global"].block_kinds() == [["W"] * 2, ["W"] * 2, ["G"] * 4, ["G"] * 2]
    # ~8 x 8 sampled keys per deformable block at a 480 input (stage sides 120/60/30/15)
    for side, k, s in zip((120, 60, 30, 15), cpu.offset_kernels, cpu.offset_strides):
        assert (side + 2 * (k // 2) - k) // s + 1 == 8
    for name in CONFIGS:  # every registered config is valid and builds (no forward: speed)
        assert isinstance(build_model(name), CPRPN)


def test_config_dict_round_trip_and_unknown_keys():
    cfg = CONFIGS["tiny"]
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert build_model(cfg.to_dict()).config == cfg
    with pytest.raises(ConfigError, match="unknown keys.*'dimz'"):
        build_model({**cfg.to_dict(), "dimz": [1, 2, 3, 4]})
    with pytest.raises(ConfigError, match="unknown model config"):
        build_model("huge")
    with pytest.raises(ConfigError, match="divisible"):
        build_model({"dims": [8, 16, 32, 64], "heads": [3, 1, 1, 1]})
    with pytest.raises(ConfigError, match="attention"):
        build_model({"attention": "swin"})
    with pytest.raises(ConfigError, match="4 entries"):
        ModelConfig(depths=(1, 1, 1))


def test_bad_input_is_a_clear_error(tiny):
    with pytest.raises(ConfigError, match=r"\(B, 2, H, W\)"):
        tiny(torch.zeros(1, 3, 32, 32))
    with pytest.raises(ConfigError, match="float"):
        tiny(torch.zeros(1, 2, 32, 32, dtype=torch.long))
    with pytest.raises(ConfigError, match="predict_proba"):
        InferenceSession(tiny, "eager").predict_proba(np.zeros((3, 32, 32)))
    with pytest.raises(ConfigError, match="backend"):
        InferenceSession(tiny, "tensorrt")


def test_predict_proba_is_softmax_of_corridor_class(tiny):
    x = _input(2, 40, 52, seed=3)
    sess = InferenceSession(tiny, "eager")
    p = sess.predict_proba(x.numpy())
    with torch.no_grad():
        want = tiny(x).softmax(1)[:, 1].numpy()
    assert p.shape == (2, 40, 52)
    np.testing.assert_allclose(p, want, atol=1e-6)
    np.testing.assert_allclose(sess.predict_proba(x[0].numpy()), want[0], atol=1e-6)


@pytest.mark.parametrize("backend", ["inference_mode", "channels_last", "torchscript", "onnx"])
def test_backends_match_eager(tiny, backend, tmp_path):
    if backend == "onnx":
        pytest.importorskip("onnxruntime")
        pytest.importorskip("onnx")
    x = _input(1, 50, 70, seed=4).numpy()[0]
    want = InferenceSession(tiny, "eager").predict_proba(x)
    sess = InferenceSession(tiny, backend, cache_dir=tmp_path)
    np.testing.assert_allclose(sess.predict_proba(x), want, atol=1e-4)
    np.testing.assert_allclose(sess.predict_proba(x), want, atol=1e-4)  # cached graph reused
    if backend == "onnx":
        files = list(tmp_path.glob("cprpn-*-1x2x64x96.onnx"))
        assert len(files) == 1


def test_auto_backend_is_known(tiny, tmp_path):
    sess = InferenceSession(tiny, "auto", cache_dir=tmp_path)
    assert sess.backend in BACKENDS
    p = sess.predict_proba(_input(1, 32, 32).numpy()[0])
    assert p.shape == (32, 32) and ((p >= 0) & (p <= 1)).all()


def test_fastest_keeps_the_faster_backend_per_shape(tiny, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    import cprpn.models.export as ex

    x = _input(1, 50, 70, seed=4).numpy()[0]
    want = InferenceSession(tiny, "eager").predict_proba(x)
    key = (1, 2, 64, 96)
    for onnx_faster in (False, True):  # the choice follows the timings
        times = iter([1.0, 2.0] if onnx_faster else [2.0, 1.0])  # (onnx, channels_last) seconds
        monkeypatch.setattr(ex, "_best_time", lambda run, t: next(times))
        sess = InferenceSession(tiny, "fastest", cache_dir=tmp_path)
        np.testing.assert_allclose(sess.predict_proba(x), want, atol=1e-4)
        assert sess.chosen == {key: "onnx" if onnx_faster else "channels_last"}
    assert list(tmp_path.glob("cprpn-*-1x2x64x96.onnx"))  # the export is cached for later processes
    monkeypatch.setattr(ex, "_has_onnxruntime", lambda: False)
    plain = InferenceSession(tiny, "fastest", cache_dir=tmp_path / "none")
    np.testing.assert_allclose(plain.predict_proba(x), want, atol=1e-4)
    assert plain.chosen == {key: "channels_last"} and not (tmp_path / "none").exists()


def test_training_after_inference_mode_reuses_caches():
    """Masks/grids cached during an inference_mode call must not poison a later training step."""
    torch.manual_seed(5)
    model = build_model("tiny")
    x = _input(1, 64, 64)
    model.eval()
    with torch.inference_mode():
        model(x)
    model.train()
    model(x).square().mean().backward()
    assert all(p.grad is not None for p in model.parameters())
    glob = build_model("tiny-global")
    with torch.inference_mode():
        glob(x)
    glob(x).sum().backward()


@pytest.mark.parametrize("stride", [2, 4])
def test_an_early_stopping_decoder_still_answers_every_pixel(stride):
    torch.manual_seed(0)
    cfg = CONFIGS["tiny"].replace(out_stride=stride)
    model = build_model(cfg).eval()
    names = {n.split(".")[0] for n, _ in model.decoder.named_parameters()}
    assert "up1" not in names and "conv1" not in names  # no full-resolution stage
    assert ("conv2" in names) == (stride == 2)
    with torch.no_grad():
        out = model(_input(2, 50, 70))
    assert out.shape == (2, 2, 50, 70) and torch.isfinite(out).all()
    # the upsampled logits vary smoothly: neighbours within one output cell stay close
    assert (out[..., 1:, :] - out[..., :-1, :]).abs().max() < out.abs().max()
    for bad in (3, 0, True):
        with pytest.raises(ConfigError, match="out_stride"):
            CONFIGS["tiny"].replace(out_stride=bad)


def test_the_nano_proposer_is_a_small_cprpn():
    nano, lite = build_model("cpu-nano"), build_model("cpu-lite")
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(nano) * 4 < count(lite)
    assert nano.config.in_chans == lite.config.in_chans == 3 and nano.config.out_stride == 2
    assert all(k == ["D"] for k in nano.config.block_kinds())  # deformable attention throughout
