"""Reference models on the CPU with small inputs: shapes, correlation, fusion, losses, training."""
import os

import numpy as np
import pytest

if os.environ.get("CI"):
    import torch  # the models extra is part of `make test`: CI must not skip these
else:
    torch = pytest.importorskip("torch")
from torch import nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from ul14tools.models import create_model  # noqa: E402
from ul14tools.models.backbones import PyramidBackbone, VitBackbone, load_local_weights  # noqa: E402
from ul14tools.models.losses import batch_targets, hanning_window, loss_weights, weighted_bce  # noqa: E402
from ul14tools.models.summary import count_linear_conv_macs, summarize_model  # noqa: E402
from ul14tools.models.xcorr import cross_correlation  # noqa: E402


@pytest.mark.parametrize("method", ["direct", "fft", "auto"])
@pytest.mark.parametrize("k, pad", [(8, None), (5, None), (4, 0), (16, None)])
def test_cross_correlation_equals_a_per_sample_loop(k, pad, method):
    g = torch.Generator().manual_seed(k)
    uav = torch.randn(3, 6, k, k, generator=g, dtype=torch.float64)
    sat = torch.randn(3, 6, 20, 17, generator=g, dtype=torch.float64)
    got = cross_correlation(uav, sat, padding=pad, method=method)
    p = k // 2 if pad is None else pad
    for b in range(3):  # the naive way: one conv per sample, summed over channels
        ref = F.conv2d(sat[b:b + 1], uav[b:b + 1], padding=p)
        torch.testing.assert_close(got[b:b + 1], ref, rtol=1e-10, atol=1e-10)
    assert got.shape == (3, 1, 20 + 2 * p - k + 1, 17 + 2 * p - k + 1)
    with pytest.raises(ValueError, match="batch and channels differ"):
        cross_correlation(uav[:2], sat)


def test_full_size_shapes_of_every_stage():
    torch.manual_seed(0)
    model = create_model("wamf-fpi").eval()
    uav, sat = torch.randn(1, 3, 128, 128), torch.randn(1, 3, 400, 400)
    with torch.no_grad():
        s = model.sat_branch(sat)
        u = model.uav_branch(uav)
        assert [tuple(f.shape[1:]) for f in s] == [(64, 100, 100), (128, 50, 50), (320, 25, 25)]
        assert [tuple(f.shape[1:]) for f in u] == [(64, 32, 32), (128, 16, 16), (320, 8, 8)]
        assert {k: tuple(f.shape[1:]) for k, f in model.uav_neck(u).items()} == \
            {0: (64, 32, 32), 1: (64, 16, 16), 2: (64, 8, 8)}
        assert {k: tuple(f.shape[1:]) for k, f in model.sat_neck(s).items()} == {0: (64, 100, 100)}
        maps = model.correlation_maps(uav, sat)
        assert [tuple(m.shape) for m in maps] == [(1, 1, 101, 101)] * 3
        assert tuple(model(uav, sat).shape) == (1, 1, 400, 400)
    fpi = create_model("fpi").eval()
    with torch.no_grad():
        assert tuple(fpi.sat_branch(sat)[0].shape) == (1, 384, 25, 25)
        assert tuple(fpi(uav, sat).shape) == (1, 1, 26, 26)


def _small(name="wamf-fpi", **kw):
    torch.manual_seed(0)
    return create_model(name, sat_size=64, uav_size=32, **kw)


@pytest.mark.parametrize("options, shape", [
    ({}, (2, 1, 64, 64)),
    ({"upsample": False}, (2, 1, 17, 17)),            # 16 x 16 satellite level, kernels 2, 4, 8
    ({"pyramid": False}, (2, 1, 64, 64)),
    ({"pyramid": False, "upsample": False}, (2, 1, 5, 5)),  # last stages: 4 x 4 with 2 x 2
    ({"branches": ("A3",)}, (2, 1, 64, 64)),
    ({"fusion": "equal"}, (2, 1, 64, 64)),
])
def test_ablation_switches(options, shape):
    model = _small(**options).eval()
    with torch.no_grad():
        assert tuple(model(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 64, 64)).shape) == shape
    if options.get("fusion") == "equal":
        assert model.fusion_logits is None
        torch.testing.assert_close(model.fusion_weights(), torch.full((3,), 1 / 3))
    if "branches" in options:
        assert model.branches == ("A3",)
    with pytest.raises(ValueError):
        _small(branches=("A4",))


@pytest.mark.parametrize("name, options", [("wamf-fpi", {}), ("wamf-fpi", {"branches": ("A2",)}),
                                           ("wamf-fpi", {"pyramid": False}), ("wamf-fpi", {"fusion": "equal"}),
                                           ("fpi", {})])
def test_every_parameter_takes_part_in_the_loss(name, options):
    """DistributedDataParallel only averages gradients it sees: an unused parameter would
    silently leave part of the model unsynchronised across processes."""
    model = _small(name, **options)
    out = model(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 64, 64))
    out.square().mean().backward()
    unused = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert unused == []


def test_fusion_weights_stay_normalised_while_training():
    model = _small()
    for p in model.parameters():
        p.requires_grad_(False)  # only the fusion logits learn here: fast, and enough
    model.fusion_logits.requires_grad_(True)
    with torch.no_grad():
        model.fusion_logits.copy_(torch.tensor([2.0, -1.0, 0.5]))
    opt = torch.optim.SGD([model.fusion_logits], lr=10.0)
    uav, sat = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 64, 64)
    for _ in range(3):
        out = model(uav, sat)
        opt.zero_grad()
        out.mean().backward()
        opt.step()
        w = model.fusion_weights().detach()
        assert torch.all(w > 0) and float(w.sum()) == pytest.approx(1.0, abs=1e-6)
    model.eval()  # no drop path: two passes see the same network
    with torch.no_grad():  # and the heatmap is exactly that weighted sum of A1..A3
        maps = model.correlation_maps(uav, sat)
        fused = sum(wi * m for wi, m in zip(model.fusion_weights(), maps))
        torch.testing.assert_close(model(uav, sat, upsample=False), fused)
    assert not torch.allclose(model.fusion_weights(), torch.full((3,), 1 / 3))


def test_hanning_window_by_hand():
    r = 5
    n = np.arange(r + 2)
    h = 0.5 - 0.5 * np.cos(2 * np.pi * n / (r + 1))  # numpy.hanning(M), M = r + 2
    expected = np.outer(h, h)[1:-1, 1:-1]
    np.testing.assert_allclose(hanning_window(r), expected / expected.sum())
    w = hanning_window(33)
    assert w.shape == (33, 33) and w.sum() == pytest.approx(1.0)
    assert np.unravel_index(w.argmax(), w.shape) == (16, 16)
    np.testing.assert_allclose(w, w.T)
    np.testing.assert_allclose(w, w[::-1, ::-1])


@pytest.mark.parametrize("hanning", [True, False])
def test_loss_weights_sum_and_shape(hanning):
    ng = 15.0
    target, weight = loss_weights(100, 120, 40, 70, center_r=33, negative_weight=ng, hanning=hanning)
    pos = target == 1
    assert pos.sum() == 33 * 33 and target[40 - 16:40 + 17, 70 - 16:70 + 17].all()
    assert weight[pos].sum() == pytest.approx(1 / (ng + 1), rel=1e-5)
    assert weight[~pos].sum() == pytest.approx(ng / (ng + 1), rel=1e-5)
    assert weight.sum() == pytest.approx(1.0, rel=1e-5)
    np.testing.assert_allclose(weight[~pos], ng / (100 * 120 - 33 * 33) / (ng + 1), rtol=1e-5)
    if hanning:
        assert np.unravel_index(weight.argmax(), weight.shape) == (40, 70)
        assert weight[40 - 16, 70] < weight[40, 70]
    else:
        np.testing.assert_allclose(weight[pos], 1 / (33 * 33) / (ng + 1), rtol=1e-5)


def test_loss_weights_at_the_border_are_renormalised():
    target, weight = loss_weights(50, 50, 0, 49, center_r=33, negative_weight=15.0)
    assert target.sum() == 17 * 17  # the quarter of the square inside the map
    assert weight[target == 1].sum() == pytest.approx(1 / 16, rel=1e-5)
    assert weight[0, 49] == weight[target == 1].max()
    with pytest.raises(ValueError, match="outside"):
        loss_weights(50, 50, 50, 0)


def test_a_few_steps_lower_the_loss():
    model = _small()
    torch.manual_seed(1)
    uav, sat = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 64, 64)
    rows, cols = [10, 20, 30, 50], [12, 40, 25, 5]
    target, weight = batch_targets(64, 64, rows, cols, center_r=9, negative_weight=15.0, hanning=True)
    opt = torch.optim.AdamW(model.parameters(), lr=4e-4)  # the paper's lr
    losses = []
    for _ in range(6):
        loss = weighted_bce(model(uav, sat), target, weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.8 * losses[0], losses


def test_local_pretrained_weights(tmp_path):
    import timm

    torch.manual_seed(3)
    source = timm.create_model("twins_pcpvt_small", pretrained=False)
    path = tmp_path / "pcpvt.pth"
    torch.save({"state_dict": source.state_dict()}, path)
    backbone = PyramidBackbone("twins_pcpvt_small", pretrained=str(path))
    torch.testing.assert_close(backbone.model.patch_embeds[0].proj.weight, source.patch_embeds[0].proj.weight)
    vit_src = timm.create_model("deit_small_patch16_224", pretrained=False)
    vpath = tmp_path / "deit.pth"
    torch.save(vit_src.state_dict(), vpath)
    vit = VitBackbone("deit_small_patch16_224", img_size=128, pretrained=str(vpath))  # pos embed resampled
    assert vit.model.pos_embed.shape == (1, 65, 384)
    torch.testing.assert_close(vit.model.blocks[0].attn.qkv.weight, vit_src.blocks[0].attn.qkv.weight)
    junk = tmp_path / "junk.pth"
    torch.save({"x": torch.zeros(3)}, junk)
    with pytest.raises(ValueError, match="none of its 1 tensors fit"):
        load_local_weights(vit.model, junk)
    with pytest.raises(FileNotFoundError):
        load_local_weights(vit.model, tmp_path / "missing.pth")


def test_mac_counter_by_hand():
    model = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.Flatten(), nn.Linear(8 * 10 * 10, 5))
    macs = count_linear_conv_macs(model, torch.zeros(2, 3, 10, 10))
    assert macs == 2 * (8 * 10 * 10 * 3 * 3 * 3) + 2 * 800 * 5


def test_summary_beside_table_2():
    said = []
    fpi, wamf = summarize_model("fpi", progress=said.append), summarize_model("wamf-fpi")
    assert said and all(m.startswith("fpi: ") for m in said)
    assert fpi["output_shape"] == [1, 1, 26, 26] and wamf["output_shape"] == [1, 1, 400, 400]
    # as counted in the paper, the counts are Table 2's (rounded as it prints them)
    assert round(fpi["params_m"]["as_counted_in_paper"], 2) == 44.48
    assert round(wamf["params_m"]["as_counted_in_paper"], 2) == 48.50
    assert round(fpi["gmacs"]["linear_conv_as_counted_in_paper"], 2) == 14.88
    assert wamf["gmacs"]["linear_conv_as_counted_in_paper"] == pytest.approx(13.32, abs=0.015)
    assert abs(fpi["params_vs_paper"]) < 1e-3 and abs(wamf["params_vs_paper"]) < 1e-3
    assert fpi["gmacs"]["linear_conv"] == fpi["gmacs"]["linear_conv_as_counted_in_paper"]  # the same network
    assert fpi["gmacs"]["all"] > fpi["gmacs"]["linear_conv"] * 1.1  # attention adds a lot
    # our WAMF-FPI runs neither PCPVT-S's fourth stage nor the two unread satellite neck convs
    assert wamf["params_m"]["used"] < wamf["params_m"]["as_counted_in_paper"]
    assert wamf["gmacs"]["linear_conv"] < wamf["gmacs"]["linear_conv_as_counted_in_paper"] - 1.5


def test_unknown_model():
    with pytest.raises(ValueError, match="unknown model"):
        create_model("resnet")


@pytest.mark.parametrize("k, a", [(4, 0), (4, 5), (8, 3), (16, 0)])
def test_correlation_peak_lands_on_the_matched_position(k, a):
    """Plant the UAV's feature patch at satellite cells a .. a + k - 1; the argmax cell, mapped by
    cell_position, must be the patch centre: (a + k / 2) cells x stride pixels."""
    from ul14tools.models.xcorr import cell_position

    g = torch.Generator().manual_seed(a)
    n, stride = 24, 4
    sat = torch.randn(1, 8, n, n, generator=g, dtype=torch.float64)
    uav = sat[:, :, a:a + k, 2:2 + k].clone()
    heat = cross_correlation(uav, sat)
    cells = heat.shape[-1]
    assert cells == n + 1
    i, j = divmod(int(torch.argmax(heat)), cells)
    assert cell_position(i, cells, n * stride) == (a + k / 2) * stride
    assert cell_position(j, cells, n * stride) == (2 + k / 2) * stride


def test_labels_go_to_the_nearest_cell_and_back():
    from ul14tools.models.train import labels_on_map
    from ul14tools.models.xcorr import cell_position

    pixels = torch.arange(0, 400).repeat(2, 1).T
    cells = labels_on_map(pixels, 26, 400)
    back = cell_position(cells[:, 0].double(), 26, 400)
    assert float((back - pixels[:, 0]).abs().max()) <= 400 / 25 / 2 + 1e-9  # within half a cell
    torch.testing.assert_close(labels_on_map(pixels, 400, 400), pixels)  # same-size maps: identity


def test_center_r_scales_from_the_400_pixel_reference():
    from ul14tools.models.train import TrainConfig, center_r_for

    cfg = TrainConfig(model="wamf-fpi", data="", out="")
    wamf, fpi = _small(), _small("fpi")
    assert center_r_for(wamf, 400, cfg) == 33
    assert center_r_for(wamf, 160, cfg) == 13  # 33 * 160 / 400 = 13.2
    assert center_r_for(wamf, 101, cfg) == 9   # 8.3: the nearest odd side
    assert center_r_for(wamf, 96, cfg) == 7    # 7.9: 7 is nearer than 9
    assert center_r_for(wamf, 26, cfg) == 3    # 2.1
    assert center_r_for(fpi, 26, cfg) == 1
    assert center_r_for(wamf, 200, TrainConfig(model="wamf-fpi", data="", out="", center_r=21)) == 11


def test_correlation_does_not_overflow_in_half_precision():
    g = torch.Generator().manual_seed(0)
    uav = (torch.randn(1, 64, 32, 32, generator=g) * 1.2).half()
    sat = (torch.randn(1, 64, 100, 100, generator=g) * 1.2).half()
    sat[:, :, 20:52, 30:62] = uav[0]  # a strong match: 65,536 products of about 1.4
    out = cross_correlation(uav, sat, scale=0.001)
    assert out.dtype == torch.float32 and torch.isfinite(out).all() and float(out.max()) > 65.504 * 1.2 / 1.2


def test_weights_of_another_variant_are_refused(tmp_path):
    import timm

    other = timm.create_model("twins_pcpvt_small", pretrained=False, depths=[2, 2, 2, 2])
    path = tmp_path / "other.pth"
    torch.save(other.state_dict(), path)
    with pytest.raises(ValueError, match="tensors of Twins are missing or of another shape"):
        PyramidBackbone("twins_pcpvt_small", pretrained=str(path))


def test_pyramid_levels_are_chosen_by_stride():
    from ul14tools.models.backbones import pyramid_indices

    pcpvt = [{"reduction": r} for r in (4, 8, 16, 32)]
    cnn = [{"reduction": r} for r in (2, 4, 8, 16, 32)]  # a ResNet's stem comes first
    assert pyramid_indices(pcpvt, 3) == (0, 1, 2)
    assert pyramid_indices(cnn, 3) == (1, 2, 3)
    with pytest.raises(ValueError, match="stride 16"):
        pyramid_indices([{"reduction": r} for r in (4, 8)], 3)


def test_a_cnn_backbone_gives_the_same_geometry_as_pcpvt():
    backbone = PyramidBackbone("resnet18")
    feats = backbone(torch.randn(1, 3, 64, 64))
    assert [tuple(f.shape[-2:]) for f in feats] == [(16, 16), (8, 8), (4, 4)]
    assert backbone.channels == [64, 128, 256]
    model = _small(backbone="resnet18", upsample=False).eval()
    with torch.no_grad():
        assert tuple(model(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 64, 64)).shape) == (2, 1, 17, 17)


@pytest.mark.parametrize("name", ["fpi", "wamf-fpi"])
def test_inference_layout_changes_no_result(name):
    from ul14tools.models.infer import coarse_logits, for_inference

    torch.manual_seed(3)
    model = _small(name).eval()
    uav, sat = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        before = coarse_logits(model, uav, sat)
        conv = next(m for m in model.modules() if isinstance(m, nn.Conv2d) and m.kernel_size != (1, 1))
        assert not conv.weight.is_contiguous(memory_format=torch.channels_last)
        for_inference(model)
        assert conv.weight.is_contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(coarse_logits(model, uav, sat), before, rtol=1e-4, atol=1e-6)


def test_allocator_tuning_reports_what_it_did(monkeypatch):
    import ctypes
    import sys

    from ul14tools.models import allocator

    if sys.platform.startswith("linux"):
        assert allocator.keep_freed_memory() is True  # glibc accepts both settings
    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append((param, value))
            return 0  # refused

    monkeypatch.setattr(ctypes, "CDLL", lambda name: FakeLibc())
    assert allocator.keep_freed_memory() is False
    assert calls[0] == (-3, 32 * 1024 * 1024)

    def missing(name):
        raise OSError("no C library")

    monkeypatch.setattr(ctypes, "CDLL", missing)
    assert allocator.keep_freed_memory() is False
