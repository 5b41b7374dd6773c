"""The training step's quicker code against the plain formulas it replaced.

The references are `benchmarks.plain_formulas` (the formulas as first written, and as
autograd differentiates them). SIGReg's characteristic means through autograd's own
backward and AdamW's and clipping's per-parameter loops give the same bytes: a whole
training run with them patched back in must end in the same weights, bit for bit. The
encoder (patches normalised as bytes, the patch convolution as a matmul, the CLS token alone
through the last block) computes the ViT's function in another order of float sums: its
normalised patches have the plain formula's bytes, its output and gradients agree within
float tolerance."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from benchmarks.plain_formulas import encoder_forward as _reference_encoder
from benchmarks.plain_formulas import normalize as _reference_normalize
from benchmarks.plain_formulas import plain_formulas
from benchmarks.plain_formulas import sigreg as _reference_sigreg
from intact.cells import get_objective
from intact.models.encoder import ViTEncoder
from intact.models.sigreg import sigreg
from intact.presets import get_preset
from intact.train import TrainConfig, load_checkpoint, train


def _patch_order(x: torch.Tensor, patch: int) -> torch.Tensor:
    """A normalised (B, 3, H, W) frame as (B, patches, 3 * patch * patch), weight order."""
    b, c, h, w = x.shape
    x = x.reshape(b, c, h // patch, patch, w // patch, patch).permute(0, 2, 4, 1, 3, 5)
    return x.reshape(b, (h // patch) * (w // patch), c * patch * patch)


@pytest.mark.parametrize(
    ("size", "patch", "batch"), [(32, 16, 384), (32, 16, 1), (64, 8, 7), (224, 14, 2)]
)
def test_patches_hold_the_normalised_bytes_in_the_convolution_weights_order(size, patch, batch):
    enc = ViTEncoder(size, patch, 48, 1, 4)
    gen = torch.Generator().manual_seed(size + batch)
    pixels = torch.randint(0, 256, (batch, size, size, 3), dtype=torch.uint8, generator=gen)
    want = _patch_order(_reference_normalize(enc, pixels), patch)
    assert torch.equal(enc.patches(pixels), want)
    with torch.no_grad():  # the convolution is the matmul of each patch with its weight
        conv = enc.patch_embed(_reference_normalize(enc, pixels)).flatten(2).transpose(1, 2)
        mm = want @ enc.patch_embed.weight.reshape(48, -1).T + enc.patch_embed.bias
        torch.testing.assert_close(mm, conv, rtol=1e-5, atol=1e-5)


def test_every_byte_value_of_every_channel_normalises_as_the_formula_does():
    """All 256 values in each channel, at positions in and out of a vector's width."""
    enc = ViTEncoder(32, 16, 48, 1, 4)
    ramp = torch.arange(5 * 32 * 32).view(5, 32, 32, 1) * 7 + torch.tensor([0, 1, 2])
    pixels = (ramp % 256).to(torch.uint8)
    assert all(len(pixels[..., c].unique()) == 256 for c in range(3))
    want = _patch_order(_reference_normalize(enc, pixels), 16)
    assert torch.equal(enc.patches(pixels), want)


@pytest.mark.parametrize(
    ("size", "patch", "width", "depth", "heads"),
    [(32, 16, 48, 3, 4), (32, 16, 32, 1, 2), (64, 8, 48, 2, 4), (224, 14, 192, 2, 3)],
)
def test_the_encoder_computes_the_plain_vits_function(size, patch, width, depth, heads):
    """The CLS embedding and every parameter's gradient against the ViT as written (the
    patch convolution, every token through every block): in float64 the same to 1e-10, and
    in float32 no further from the float64 answer than the plain formulas' own float32."""
    torch.manual_seed(size + depth)
    enc = ViTEncoder(size, patch, width, depth, heads)
    pixels = torch.randint(0, 256, (6, size, size, 3), dtype=torch.uint8)
    weights = torch.randn(6, width)

    def run(model: ViTEncoder, plain: bool) -> list[torch.Tensor]:
        model.zero_grad()
        z = _reference_encoder(model, pixels) if plain else model(pixels)
        (z * weights.to(z.dtype)).sum().backward()
        return [z.detach(), *(p.grad.clone() for p in model.parameters())]

    quick, plain = run(enc, False), run(enc, True)
    double = copy.deepcopy(enc).double()
    truth, quick64 = run(double, True), run(double, False)
    for q, p, t, q64 in zip(quick, plain, truth, quick64, strict=True):
        torch.testing.assert_close(q64, t, rtol=1e-10, atol=1e-12)
        plain_error = (p.double() - t).abs().max().item()
        assert (q.double() - t).abs().max().item() <= 4 * plain_error + 1e-7 * t.abs().max().item()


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
    """A model trained for two epochs with the quicker code and with the exact references
    patched in (the encoder stays): the same weights and optimiser moments, bit for bit."""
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

    with plain_formulas(encoder=False):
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
