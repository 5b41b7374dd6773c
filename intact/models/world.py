"""The LeWM world model with the optional INTACT Predictor (its configuration,
`ModelConfig`, lives in `intact.models.config`, which imports no torch)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from intact.models.action import ActionEmbedder
from intact.models.actor import (
    Call,
    IntactPredictor,
    check_goal_intent,
    goal_coordinate,
    steps_left,
)
from intact.models.config import ModelConfig
from intact.models.encoder import Projector, ViTEncoder
from intact.models.predictor import ForwardPredictor

# Candidate rows per imagination chunk (see `WorldModel.imagine`).
IMAGINE_ROWS = 512


class WorldModel(nn.Module):
    """Encoder + projector, action embedder, Forward Predictor + prediction projector, and
    (unless the objective has no actor, as in LeWM) the INTACT Predictor.

    Actions inside the model are z-scored action blocks of size action_block * action_dim;
    the training-split statistics travel with the checkpoint as buffers so a planner can
    convert its plan back to raw environment actions.
    """

    def __init__(
        self,
        cfg: ModelConfig,
        encoder: ViTEncoder | None = None,
        projector: Projector | None = None,
    ) -> None:
        """`encoder` and `projector` are given when several task heads share them (see
        `intact.models.multitask`): the multitask model owns (registers) them, and a head
        only refers to them, so each shared parameter appears once in `parameters()` and
        `state_dict()`. Otherwise the model builds and owns its own."""
        super().__init__()
        self.cfg = cfg
        d = cfg.latent_dim
        if encoder is not None and projector is not None:
            self.__dict__["encoder"] = encoder  # a reference, not a submodule
            self.__dict__["projector"] = projector
        else:
            self.encoder = ViTEncoder(
                cfg.image_size, cfg.patch, cfg.enc_width, cfg.enc_depth, cfg.enc_heads
            )
            self.projector = Projector(cfg.enc_width, cfg.proj_hidden, d)
        self.action_embedder = ActionEmbedder(cfg.block_dim, d)
        self.predictor = ForwardPredictor(
            d,
            cfg.history,
            cfg.pred_depth,
            cfg.pred_heads,
            cfg.pred_dim_head,
            cfg.pred_mlp,
            cfg.pred_dropout,
        )
        self.pred_projector = Projector(d, cfg.proj_hidden, d)
        self.actor: IntactPredictor | None = (
            IntactPredictor(
                d,
                cfg.block_dim,
                cfg.actor_width,
                cfg.actor_layers,
                sharing=cfg.actor_sharing,
                condition=cfg.actor_condition,
                interaction=cfg.actor_interaction,
            )
            if cfg.has_actor
            else None
        )
        self.register_buffer("action_mean", torch.zeros(cfg.action_dim))
        self.register_buffer("action_std", torch.ones(cfg.action_dim))
        # The goal call's coordinate as trained (set from the checkpoint's objective and
        # window by `set_goal_intent`): every planner deploys `goal_intent_at`.
        self.goal_intent = "displacement"
        self.intent_horizon = 1

    def set_goal_intent(self, kind: str, horizon: int) -> None:
        """The objective's goal intent and the H of its training windows (frames - 1)."""
        check_goal_intent(kind)
        if int(horizon) < 1:
            raise ValueError(f"intent horizon must be >= 1, got {horizon!r}")
        self.goal_intent, self.intent_horizon = kind, int(horizon)

    # -- parameter bookkeeping -------------------------------------------------------------
    def backbone_parameters(self) -> int:
        """Trainable parameters of everything but the actor (the paper's 'backbone')."""
        mods = [
            self.encoder,
            self.projector,
            self.action_embedder,
            self.predictor,
            self.pred_projector,
        ]
        return sum(p.numel() for m in mods for p in m.parameters() if p.requires_grad)

    def actor_parameters(self) -> int:
        return 0 if self.actor is None else sum(p.numel() for p in self.actor.parameters())

    # -- action scaling --------------------------------------------------------------------
    def set_action_stats(self, mean: Tensor, std: Tensor) -> None:
        self.action_mean.copy_(mean.to(self.action_mean))
        self.action_std.copy_(std.to(self.action_std))

    def normalize_block(self, raw: Tensor) -> Tensor:
        """raw (..., action_block, action_dim) -> z-scored flat block (..., block_dim)."""
        z = (raw - self.action_mean) / self.action_std
        return z.flatten(-2)

    def denormalize_block(self, block: Tensor) -> Tensor:
        """z-scored flat block (..., block_dim) -> raw (..., action_block, action_dim)."""
        raw = block.unflatten(-1, (self.cfg.action_block, self.cfg.action_dim))
        return raw * self.action_std + self.action_mean

    def zero_action_block(self, batch: int) -> Tensor:
        """The previous action at an episode start: raw zeros, then z-scored."""
        raw = torch.zeros(
            batch, self.cfg.action_block, self.cfg.action_dim, device=self.action_mean.device
        )
        return self.normalize_block(raw)

    # -- the three calls -------------------------------------------------------------------
    def encode(self, pixels: Tensor) -> Tensor:
        """uint8 (..., H, W, 3) -> latents (..., d)."""
        lead = pixels.shape[:-3]
        z = self.projector(self.encoder(pixels.reshape(-1, *pixels.shape[-3:])))
        return z.reshape(*lead, -1)

    def predict(self, z: Tensor, a: Tensor) -> Tensor:
        """Teacher-forced next latents: z, a of shape (B, n, .) with n <= history -> (B, n, d)."""
        return self.pred_projector(self.predictor(z, self.action_embedder(a)))

    def predict_next(self, z_hist: Tensor, a_hist: Tensor) -> Tensor:
        """Next latent after the last of (B, n, d) latents and (B, n, block) aligned actions,
        using at most the last `history` of them."""
        h = self.cfg.history
        return self.predict(z_hist[:, -h:], a_hist[:, -h:])[:, -1]

    def rollout(self, z_hist: Tensor, a_hist: Tensor, actions: Tensor) -> Tensor:
        """Imagine (B, H, block) planned actions from a real history.

        z_hist (B, n, d) ends with the current latent; a_hist (B, n-1, block) are the blocks
        executed between them. Returns the predicted latents (B, H, d)."""
        return self.imagine(z_hist, a_hist, actions.unsqueeze(1))[:, 0]

    def imagine(self, z_hist: Tensor, a_hist: Tensor, candidates: Tensor) -> Tensor:
        """Roll out K candidate sequences (B, K, H, block) from each episode's shared history
        in one batched call per step -> predicted latents (B, K, H, d).

        The same arithmetic as calling `predict_next` on a sliding window, minus the work it
        would repeat: action embeddings and their AdaLN modulations are per-token, so each is
        computed once (the history's once per episode, not per candidate) rather than once per
        window it falls in, and only the last position of the last block is evaluated.

        Episodes go through in chunks of about `IMAGINE_ROWS` candidate rows: activations of
        that size stay in a core's cache, which measured 1.5x faster on CPU than one batch
        of 15,000 rows (50 episodes x 300 candidates)."""
        b, k = candidates.shape[:2]
        per = max(1, IMAGINE_ROWS // k)
        if b > per:
            return torch.cat(
                [
                    self._imagine(z_hist[i : i + per], a_hist[i : i + per], candidates[i : i + per])
                    for i in range(0, b, per)
                ]
            )
        return self._imagine(z_hist, a_hist, candidates)

    def _imagine(self, z_hist: Tensor, a_hist: Tensor, candidates: Tensor) -> Tensor:
        b, k, horizon, blk = candidates.shape
        h = self.cfg.history
        n = min(z_hist.shape[1], h)
        z_hist, a_hist = z_hist[:, -n:], a_hist[:, a_hist.shape[1] - (n - 1) :]
        pred = self.predictor
        cand_mods = pred.modulations(
            self.action_embedder(candidates.reshape(b * k, horizon, blk))
        )  # (B*K, H, 6d) per block
        if n > 1:  # (B, n-1, 6d) per block, then shared by the episode's K candidates
            hist_mods = pred.modulations(self.action_embedder(a_hist))
            mods = [
                torch.cat([hm.repeat_interleave(k, dim=0), cm], dim=1)
                for hm, cm in zip(hist_mods, cand_mods, strict=True)
            ]  # (B*K, n-1+H, 6d): the modulation of every action in sequence order
        else:
            mods = cand_mods
        latents = list(z_hist.repeat_interleave(k, dim=0).unbind(1))
        out = []
        for step in range(horizon):
            end = n + step  # latents known so far; the window is the last h of them
            start = max(0, end - h)
            window = torch.stack(latents[start:end], dim=1)
            z_next = self.pred_projector(pred.forward_last(window, [m[:, start:end] for m in mods]))
            latents.append(z_next)
            out.append(z_next)
        return torch.stack(out, dim=1).view(b, k, horizon, -1)

    def goal_intent_at(self, z: Tensor, z_goal: Tensor, step: int) -> Tensor:
        """The deployed goal intent at step k of a plan (0 = the current observation): the
        training coordinate, with the waypoint's steps left H - k restarting at every
        re-plan. Displacement models ignore the step."""
        remaining = steps_left(self.intent_horizon, step)
        return goal_coordinate(z, z_goal, self.goal_intent, remaining)

    def act(
        self, z: Tensor, m: Tensor, a_prev: Tensor, call: Call = "goal"
    ) -> tuple[Tensor, Tensor]:
        """The actor's Gaussian for displacement m; planners deploy the goal call."""
        if self.actor is None:
            raise RuntimeError(
                "this model was trained without an INTACT Predictor (objective lewm)"
            )
        return self.actor(z, m, a_prev, call)
