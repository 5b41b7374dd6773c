import pytest
import torch

from intact.models.actor import LOG_STD_MAX, LOG_STD_MIN, IntactPredictor
from intact.models.sigreg import sigreg
from intact.models.world import WorldModel
from intact.presets import get_preset


def test_paper_preset_parameter_counts_match_the_paper():
    model = WorldModel(get_preset("paper").model)
    assert model.backbone_parameters() == pytest.approx(18.03e6, rel=0.02)
    assert model.actor_parameters() == pytest.approx(3.11e6, rel=0.02)


def test_lewm_model_has_no_actor_parameters(tiny_cfg):
    from dataclasses import replace

    model = WorldModel(replace(tiny_cfg, has_actor=False))
    assert model.actor is None and model.actor_parameters() == 0
    assert not any(name.startswith("actor") for name, _ in model.named_parameters())


def test_sigreg_small_on_gaussian_large_on_collapsed_and_uniform():
    g = torch.Generator().manual_seed(0)
    gauss = torch.randn(4, 2048, 2, generator=g)
    uniform = (torch.rand(4, 2048, 2, generator=g) * 2 - 1) * 3**0.5  # unit variance, not Gaussian
    collapsed = 0.01 * torch.randn(4, 2048, 2, generator=g)
    s_g = sigreg(gauss, generator=torch.Generator().manual_seed(1)).item()
    s_u = sigreg(uniform, generator=torch.Generator().manual_seed(1)).item()
    s_c = sigreg(collapsed, generator=torch.Generator().manual_seed(1)).item()
    assert s_g < 2.0  # O(1) for Gaussian embeddings, whatever the batch size
    assert s_u > 5 * s_g
    assert s_c > 50 * s_g


def test_sigreg_gradient_pushes_collapsed_embeddings_apart():
    z = (0.01 * torch.randn(256, 8)).requires_grad_()
    before = sigreg(z, generator=torch.Generator().manual_seed(0))
    before.backward()
    with torch.no_grad():
        z2 = z - 0.05 * z.grad / z.grad.norm() * z.numel() ** 0.5
    after = sigreg(z2, generator=torch.Generator().manual_seed(0))
    assert after < before


def test_actor_log_std_is_clamped():
    actor = IntactPredictor(dim=8, block_dim=4, width=16, layers=2)
    with torch.no_grad():
        actor.net.heads[0].bias[4:] = 100.0
    _, log_std = actor(torch.randn(3, 8), torch.randn(3, 8), torch.randn(3, 4))
    assert torch.all(log_std == LOG_STD_MAX)
    with torch.no_grad():
        actor.net.heads[0].bias[4:] = -100.0
    _, log_std = actor(torch.randn(3, 8), torch.randn(3, 8), torch.randn(3, 4))
    assert torch.all(log_std == LOG_STD_MIN)


def test_adaln_zero_starts_action_blind(tiny_cfg):
    """Modulation weights start at zero: before training, actions change nothing."""
    model = WorldModel(tiny_cfg).eval()
    z = torch.randn(2, 3, tiny_cfg.latent_dim)
    a1, a2 = torch.randn(2, 3, tiny_cfg.block_dim), torch.randn(2, 3, tiny_cfg.block_dim)
    assert torch.allclose(model.predict(z, a1), model.predict(z, a2))


def test_predictor_is_causal(tiny_cfg):
    model = WorldModel(tiny_cfg).eval()
    for p in model.predictor.parameters():  # break the zero init so actions matter
        torch.nn.init.normal_(p, std=0.2)
    z = torch.randn(1, 3, tiny_cfg.latent_dim)
    a = torch.randn(1, 3, tiny_cfg.block_dim)
    out = model.predict(z, a)
    z2, a2 = z.clone(), a.clone()
    z2[:, 2] += 1.0
    a2[:, 2] += 1.0
    out2 = model.predict(z2, a2)
    assert torch.allclose(out[:, :2], out2[:, :2], atol=1e-6)
    assert not torch.allclose(out[:, 2], out2[:, 2])


def test_action_block_normalisation_round_trips(tiny_cfg):
    model = WorldModel(tiny_cfg)
    model.set_action_stats(torch.tensor([0.1, -0.2]), torch.tensor([0.5, 2.0]))
    raw = torch.randn(4, tiny_cfg.action_block, tiny_cfg.action_dim)
    assert torch.allclose(model.denormalize_block(model.normalize_block(raw)), raw, atol=1e-6)
    zero = model.zero_action_block(1)
    assert torch.allclose(model.denormalize_block(zero), torch.zeros(1, 5, 2), atol=1e-6)


def _naive_rollout(model, z_hist, a_hist, actions):
    """The definition: predict_next on the sliding window of the last `history` latents."""
    h = model.cfg.history
    zs, acts, out = z_hist, a_hist, []
    for k in range(actions.shape[1]):
        acts = torch.cat([acts, actions[:, k : k + 1]], dim=1)
        z_next = model.predict_next(zs, acts)
        out.append(z_next)
        zs = torch.cat([zs, z_next.unsqueeze(1)], dim=1)[:, -h:]
        acts = acts[:, -(h - 1) :]
    return torch.stack(out, dim=1)


@pytest.mark.parametrize("n_hist", [1, 2, 3, 5])
def test_batched_imagination_equals_the_sliding_window_definition(tiny_cfg, n_hist):
    torch.manual_seed(0)
    model = WorldModel(tiny_cfg).eval()
    with torch.no_grad():  # leave the AdaLN-zero start, so actions matter
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    b, k, horizon, d, blk = 2, 4, 5, tiny_cfg.latent_dim, tiny_cfg.block_dim
    z_hist, a_hist = torch.randn(b, n_hist, d), torch.randn(b, n_hist - 1, blk)
    cand = torch.randn(b, k, horizon, blk)
    with torch.no_grad():
        fast = model.imagine(z_hist, a_hist, cand)
        for j in range(k):
            slow = _naive_rollout(model, z_hist, a_hist, cand[:, j])
            assert torch.allclose(fast[:, j], slow, atol=1e-5, rtol=1e-4)
        assert fast.std() > 0.01
