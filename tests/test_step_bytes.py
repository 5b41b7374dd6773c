"""The training step's quicker code computes the bytes of the plain formulas it replaced.

The references are `benchmarks.plain_formulas` (the formulas as first written, and as
autograd differentiates them): the pixel normalisation on the permuted view, attention's
heads as the permuted views of the projection, SIGReg's
characteristic means through autograd's own backward, AdamW's and clipping's
per-parameter loops. A whole training run with every reference patched back in must end in
the same weights, bit for bit."""

from __future__ import annotations

import contextlib
from unittest import mock

import numpy as np
import pytest
import torch

from benchmarks.plain_formulas import heads_of as _reference_heads
from benchmarks.plain_formulas import normalize as _reference_normalize
from benchmarks.plain_formulas import plain_formulas
from benchmarks.plain_formulas import sigreg as _reference_sigreg
from intact.cells import get_objective
from intact.models.attention import Attention, causal_mask
from intact.models.encoder import ViTEncoder
from intact.models.sigreg import sigreg
from intact.presets import get_preset
from intact.train import TrainConfig, load_checkpoint, train


@pytest.mark.parametrize(
    ("size", "patch", "batch"), [(32, 16, 384), (32, 16, 1), (64, 8, 7), (224, 14, 2)]
)
def test_normalized_pixels_have_the_reference_bytes_and_strides(size, patch, batch):
    enc = ViTEncoder(size, patch, 48, 1, 4)
    gen = torch.Generator().manual_seed(size + batch)
    pixels = torch.randint(0, 256, (batch, size, size, 3), dtype=torch.uint8, generator=gen)
    want, got = _reference_normalize(enc, pixels), enc.normalize(pixels)
    assert torch.equal(got, want)
    assert got.stride() == want.stride()  # the convolution reads the same layout
    with torch.no_grad():
        assert torch.equal(enc(pixels), _ref_forward(enc, pixels))


def test_every_byte_value_of_every_channel_normalises_as_the_formula_does():
    """All 256 values in each channel, at positions in and out of a vector's width."""
    enc = ViTEncoder(32, 16, 48, 1, 4)
    ramp = torch.arange(5 * 17 * 19).view(5, 17, 19, 1) * 7 + torch.tensor([0, 1, 2])
    pixels = (ramp % 256).to(torch.uint8)
    assert all(len(pixels[..., c].unique()) == 256 for c in range(3))
    assert torch.equal(enc.normalize(pixels), _reference_normalize(enc, pixels))
    floats = pixels.float()  # a float frame takes the formula itself
    assert torch.equal(enc.normalize(floats), _reference_normalize(enc, pixels))


@pytest.mark.parametrize(
    ("batch", "n", "heads", "dim_head", "exact"),
    [(384, 5, 4, 12, True), (300, 3, 4, 16, True), (64, 5, 2, 16, False), (2, 7, 3, 64, False)],
)
def test_attention_on_contiguous_heads_has_the_reference_bytes(batch, n, heads, dim_head, exact):
    """Outputs, the last query's output and the gradients, with and without the mask: the
    same bytes at the laptop presets' shapes (encoder 5 tokens x 12, predictor 3 x 16, ATen's
    small-matrix loop either way), within float tolerance where a BLAS kernel computes."""
    torch.manual_seed(n)
    attn = Attention(heads * dim_head // 2, heads, dim_head)
    x0 = torch.randn(batch, n, heads * dim_head // 2)
    results = []
    for heads_of in (None, _reference_heads):
        x = x0.clone().requires_grad_(True)
        attn.zero_grad()
        with (
            mock.patch.object(Attention, "heads_of", heads_of)
            if heads_of
            else contextlib.nullcontext()
        ):
            full, masked = attn(x), attn(x, causal_mask(n))
            last = attn.last_query(x)
            (full.square().sum() + masked.sum() + last.sum()).backward()
        results.append([full, masked, last, x.grad, *(p.grad for p in attn.parameters())])
    for got, want in zip(*results, strict=True):
        if exact:
            assert torch.equal(got, want)
        else:
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def _ref_forward(enc: ViTEncoder, pixels: torch.Tensor) -> torch.Tensor:
    x = enc.patch_embed(_reference_normalize(enc, pixels)).flatten(2).transpose(1, 2)
    x = torch.cat([enc.cls.expand(x.shape[0], -1, -1), x], dim=1) + enc.pos
    for block in enc.blocks:
        x = block(x)
    return enc.norm(x[:, 0])


@pytest.mark.parametrize("shape", [(6, 64, 64), (3, 17, 32), (40, 8)])
def test_sigreg_value_and_gradient_have_the_reference_bytes(shape):
    z0 = torch.randn(*shape, generator=torch.Generator().manual_seed(len(shape))) * 1.7
    out = []
    for fn in (sigreg, _reference_sigreg):
        z = z0.clone().requires_grad_(True)
        value = fn(z, 128, torch.Generator().manual_seed(3))
        value.backward()
        out.append((value.detach(), z.grad))
    assert torch.equal(out[0][0], out[1][0])
    assert torch.equal(out[0][1], out[1][1])


@pytest.mark.parametrize("preset", ["smoke", "laptop"])
def test_a_training_run_ends_in_the_reference_weights(tmp_path, preset):
    """A model trained for two epochs with the quicker code and with the references patched
    in: the same weights and optimiser moments, bit for bit. The laptop model with every
    reference; the smoke model's encoder (2 heads of 16) computes attention in a BLAS
    kernel, so its heads stay contiguous in both runs."""
    rng = np.random.default_rng(0)
    n_eps, ep = 6, 40
    pixels = rng.integers(0, 255, size=(n_eps * ep, 32, 32, 3), dtype=np.uint8)
    actions = rng.uniform(-1, 1, size=(n_eps * ep, 2)).astype(np.float32)
    common = {
        "pixels": pixels,
        "actions": actions,
        "ep_len": np.full(n_eps, ep, dtype=np.int64),
        "ep_offset": np.arange(n_eps, dtype=np.int64) * ep,
        "train_episodes": np.arange(5),
        "model_cfg": get_preset(preset).model,
        "train_cfg": TrainConfig(epochs=2, batch_size=8, lr=1e-3, sigreg_projections=16),
        "objective": get_objective("goal_intact"),
        "seed": 0,
    }
    quick = train(out_dir=tmp_path / "quick", **common)

    with plain_formulas(heads=preset == "laptop"):
        plain = train(out_dir=tmp_path / "plain", **common)

    for a, b in zip(quick.checkpoints, plain.checkpoints, strict=True):
        wa, _ = load_checkpoint(a.path)
        wb, _ = load_checkpoint(b.path)
        sa, sb = wa.state_dict(), wb.state_dict()
        assert sa.keys() == sb.keys()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    states = [
        torch.load(tmp_path / d / "epoch_2.state.pt", weights_only=True) for d in ("quick", "plain")
    ]
    moments = [s["optimizer"]["state"] for s in states]
    assert moments[0].keys() == moments[1].keys()
    for k in moments[0]:
        for name in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(moments[0][k][name], moments[1][k][name])
