"""OpenRoom's dynamics, predicates and renderer: a point agent in a 64 px square room."""

from __future__ import annotations

from typing import Any

import numpy as np

SIZE = 64.0
RADIUS = 3.0
SPEED = 1.0
SUCCESS_RADIUS = 6.0
PROTOCOLS: tuple[str, ...] = ("official", "moderate", "strict")
HOLDS: dict[str, int] = {"official": 1, "moderate": 1, "strict": 2}
LOW, HIGH = RADIUS, SIZE - RADIUS


def quantize(state: Any) -> np.ndarray:
    """The canonical copy: float32-exact float64, so a stored row restores exactly."""
    return np.asarray(state, dtype=np.float64).reshape(2).astype(np.float32).astype(np.float64)


def is_free(state: np.ndarray) -> bool:
    return bool(np.all(state >= LOW) and np.all(state <= HIGH))


def sample_free_state(rng: np.random.Generator) -> np.ndarray:
    return quantize(rng.uniform(LOW, HIGH, size=2))


def move(state: np.ndarray, action: Any) -> np.ndarray:
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
    return quantize(np.clip(state + SPEED * a, LOW, HIGH))


def distance(state: Any, goal: Any, protocol: str = "official") -> float:
    return float(np.linalg.norm(np.asarray(state, float) - np.asarray(goal, float)))


def success(state: Any, goal: Any, protocol: str = "official") -> bool:
    radius = SUCCESS_RADIUS / 2 if protocol == "strict" else SUCCESS_RADIUS
    return distance(state, goal, protocol) < radius


def pair_ok(start: Any, goal: Any, protocol: str) -> bool:
    """Any pair for the official protocol; the CLEAR ones drop pairs solved at the start."""
    return protocol == "official" or not success(start, goal, protocol)


def render_states(states: Any, resolution: int) -> np.ndarray:
    """(N, 2) states -> (N, R, R, 3) uint8 frames: a grey floor and a red disk."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, 2)
    scale = resolution / SIZE
    centres = (np.arange(resolution) + 0.5) / scale
    yy, xx = np.meshgrid(centres, centres, indexing="ij")
    frames = np.full((len(s), resolution, resolution, 3), 230, np.uint8)
    for i, (x, y) in enumerate(s):
        frames[i][(xx - x) ** 2 + (yy - y) ** 2 <= RADIUS**2] = (220, 40, 40)
    return frames


def render_state(state: Any, resolution: int) -> np.ndarray:
    return render_states(np.asarray(state, dtype=np.float64).reshape(1, 2), resolution)[0]
