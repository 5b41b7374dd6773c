"""`ModelConfig`: every architectural choice of the world model, apart from the model code
so that a preset or a matrix can be resolved without importing torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from intact.configs import from_dict

# The actor's ablation axes (`intact.models.actor` builds them; an objective names them).
SHARING: tuple[str, ...] = (
    "shared",
    "condition_token",
    "two_outputs",
    "independent_matched",
    "independent_double",
)
CONDITIONS: tuple[str, ...] = ("displacement", "endpoint")
INTERACTIONS: tuple[str, ...] = ("matched", "centred", "omitted")
GOAL_INTENTS: tuple[str, ...] = ("displacement", "waypoint")


@dataclass(frozen=True)
class ModelConfig:
    """Every architectural choice; the paper preset is ViT-Tiny/14 at 224."""

    image_size: int = 224
    patch: int = 14
    enc_width: int = 192
    enc_depth: int = 12
    enc_heads: int = 3
    latent_dim: int = 192
    proj_hidden: int = 2048
    history: int = 3
    pred_depth: int = 6
    pred_heads: int = 16
    pred_dim_head: int = 64
    pred_mlp: int = 2048
    pred_dropout: float = 0.1
    action_dim: int = 2
    action_block: int = 5
    actor_width: int = 1024
    actor_layers: int = 3
    has_actor: bool = True
    # the actor ablations (see intact.models.actor); the defaults are the paper's final model
    actor_sharing: str = "shared"
    actor_condition: str = "displacement"
    actor_interaction: str = "matched"

    @property
    def block_dim(self) -> int:
        return self.action_dim * self.action_block

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        return from_dict(cls, d)
