"""The CEM refit uses the sample standard deviation of the elites (issue 12, item 5): the
public LeWM / stable-worldmodel solver's rule, which our pure CEM 300x30 must reproduce."""

from __future__ import annotations

import torch

from intact.planners.cem import cem_search, elite_std


class _Recorder:
    """Just what `cem_search` asks of a context: noise (recorded) and scores (recorded;
    the cost is the distance of the sequence to a fixed target)."""

    def __init__(self, target: torch.Tensor, seed: int = 0) -> None:
        self.target = target
        self.gen = torch.Generator().manual_seed(seed)
        self.noises: list[torch.Tensor] = []
        self.scored: list[torch.Tensor] = []

    def noise(self, k: int, horizon: int) -> torch.Tensor:
        b, _, blk = self.target.shape
        n = torch.randn(b, k, horizon, blk, generator=self.gen)
        self.noises.append(n)
        return n

    def score(self, cand: torch.Tensor, penalty=None) -> torch.Tensor:
        self.scored.append(cand.clone())
        return (cand - self.target.unsqueeze(1)).pow(2).sum(dim=(-2, -1))


def test_elite_std_is_the_bessel_corrected_sample_std():
    elite = torch.tensor([1.0, 2.0, 4.0]).view(1, 3, 1, 1)
    mean = 7.0 / 3.0
    sample = ((torch.tensor([1.0, 2.0, 4.0]) - mean).pow(2).sum() / 2).sqrt()
    assert torch.allclose(elite_std(elite).flatten(), sample.view(1))
    population = ((torch.tensor([1.0, 2.0, 4.0]) - mean).pow(2).mean()).sqrt()
    assert not torch.allclose(elite_std(elite).flatten(), population.view(1))


def test_cem_samples_its_second_iteration_with_the_elites_sample_std():
    b, horizon, blk, samples, elites = 2, 3, 4, 32, 6
    target = torch.randn(b, horizon, blk, generator=torch.Generator().manual_seed(1))
    ctx = _Recorder(target)
    mean0, std0 = torch.zeros(b, horizon, blk), torch.ones(b, horizon, blk)
    cem_search(ctx, mean0, std0, samples=samples, iterations=2, elites=elites)  # type: ignore[arg-type]
    first = ctx.scored[0]
    cost = (first - target.unsqueeze(1)).pow(2).sum(dim=(-2, -1))
    idx = cost.topk(elites, dim=1, largest=False).indices
    elite = torch.gather(first, 1, idx[:, :, None, None].expand(-1, -1, horizon, blk))
    mean1 = elite.mean(dim=1)
    sample_std = elite.std(dim=1, correction=1)
    # candidates 1.. of iteration 2 are mean1 + std1 * noise (candidate 0 is the mean)
    second, noise = ctx.scored[1][:, 1:], ctx.noises[1][:, 1:]
    std1 = (second - mean1.unsqueeze(1)) / noise
    assert torch.allclose(std1, sample_std.unsqueeze(1).expand_as(std1), atol=1e-4)
    assert not torch.allclose(std1, elite.std(dim=1, correction=0).unsqueeze(1).expand_as(std1))
