"""Scripted experts that generate the training data, one module per task."""

from intact.experts.tworoom import DEFAULT_NOISE_STD, ExpertEpisode, TwoRoomExpert, rollout

__all__ = ["DEFAULT_NOISE_STD", "ExpertEpisode", "TwoRoomExpert", "rollout"]
