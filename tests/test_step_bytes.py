"""The training step's quicker code computes the bytes of the plain formulas it replaced.

The references are `benchmarks.plain_formulas` (the formulas as first written, and as
autograd differentiates them): the pixel normalisation on the permuted view, SIGReg's
characteristic means through autograd's own backward, AdamW's and clipping's
per-parameter loops. A whole training run with every reference patched back in must end in
the same weights, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from benchmarks.plain_formulas import normalize as _reference_normalize
from benchmarks.plain_formulas import plain_formulas
from benchmarks.plain_formulas import sigreg as _reference_sigreg
from intact.cells import get_objective
from intact.models.encoder import ViTEncoder
from intact.models.sigreg import sigreg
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


def test_a_training_run_ends_in_the_reference_weights(tmp_path, tiny_cfg):
    """The smoke model trained for two epochs with the quicker code and with every
    reference patched in: the same weights and optimiser moments, bit for bit."""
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
        "model_cfg": tiny_cfg,
        "train_cfg": TrainConfig(epochs=2, batch_size=8, lr=1e-3, sigreg_projections=16),
        "objective": get_objective("goal_intact"),
        "seed": 0,
    }
    quick = train(out_dir=tmp_path / "quick", **common)

    with plain_formulas():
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
