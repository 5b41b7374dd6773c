"""TwoRoom task: registration, exact restore, deterministic rendering, success, collisions."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import intact.tasks  # noqa: F401  (registers the envs)
from intact.tasks import TASKS, TWOROOM_ID
from intact.tasks import tworoom as T

TOL = 1e-4  # float32 rounding of a contact point is ~1e-5 px


def test_constants_match_the_reference_geometry() -> None:
    assert (T.WALL_X_MIN, T.WALL_X_MAX) == (107.0, 117.0)
    assert (T.DOOR_Y_MIN, T.DOOR_Y_MAX) == (35.0, 63.0)
    assert (T.FREE_MIN, T.FREE_MAX) == (21.0, 203.0)
    assert (T.AGENT_RADIUS, T.SPEED, T.SUCCESS_RADIUS) == (7.0, 5.0, 16.0)


def test_gymnasium_make_and_spaces() -> None:
    import importlib

    importlib.reload(intact.tasks)  # registering twice must be harmless
    assert TASKS["tworoom"] is T.TwoRoomEnv
    env = gymnasium.make(TWOROOM_ID, resolution=32)
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (2,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) >= {"success", "distance", "state", "goal_state"}
    assert reward == pytest.approx(-info["distance"])
    assert terminated == info["success"] and truncated is False
    env.close()
    check_env(gymnasium.make(TWOROOM_ID, resolution=32).unwrapped, skip_render_check=False)


def test_reset_options_restore_exactly_and_sampling_is_seeded() -> None:
    env = T.TwoRoomEnv(resolution=32)
    start, goal = np.array([40.25, 150.5]), np.array([180.0, 30.125])
    _, info = env.reset(options={"state": start, "goal_state": goal})
    np.testing.assert_array_equal(env.get_state(), start)
    np.testing.assert_array_equal(info["goal_state"], goal)
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(a["state"], b["state"])
    for _ in range(50):  # sampled states are free and cover both rooms
        env.reset()
        assert T.is_free(env.get_state(), tol=0.0) and T.is_free(env.get_goal_state(), tol=0.0)
    rooms = {T.room_of(T.sample_free_state(np.random.default_rng(s))[0]) for s in range(20)}
    assert rooms == {0, 1}
    with pytest.raises(ValueError, match="overlaps"):
        env.reset(options={"state": [112.0, 120.0]})  # inside the wall


def test_truncation_and_invalid_actions() -> None:
    env = T.TwoRoomEnv(resolution=32, max_episode_steps=3)
    env.reset(options={"state": [30.0, 30.0], "goal_state": [200.0, 200.0]})
    flags = [env.step([0.0, 0.0])[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    with pytest.raises(ValueError, match="protocol"):
        T.TwoRoomEnv(protocol="clear")


def test_render_is_deterministic_and_rerenders_stored_frames() -> None:
    env = T.TwoRoomEnv(resolution=64)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, 2))
        # obs["state"] is what a dataset stores (float32): it must re-render to the same bytes.
        np.testing.assert_array_equal(T.render_state(obs["state"], 64), obs["pixels"])
        np.testing.assert_array_equal(env.render(), obs["pixels"])
    states = np.stack([T.sample_free_state(rng) for _ in range(17)])
    batch = T.render_states(states, 48)
    for s, frame in zip(states, batch, strict=True):
        np.testing.assert_array_equal(T.render_state(s, 48), frame)


@pytest.mark.parametrize("resolution", [32, 48, 64, 224])
def test_render_resolutions_and_subpixel_motion(resolution: int) -> None:
    a = T.render_state([60.0, 150.0], resolution)
    b = T.render_state([61.0, 150.0], resolution)  # 1 world px = 1/7 px at 32x32
    assert a.shape == (resolution, resolution, 3) and a.dtype == np.uint8
    assert not np.array_equal(a, b), "sub-pixel motion must change the frame"
    empty = T.background(resolution)
    assert not np.array_equal(a, empty), "the agent must be drawn"
    # The goal is not drawn: the frame depends on the agent only.
    env = T.TwoRoomEnv(resolution=resolution)
    o1, _ = env.reset(options={"state": [60.0, 150.0], "goal_state": [30.0, 30.0]})
    o2, _ = env.reset(options={"state": [60.0, 150.0], "goal_state": [190.0, 190.0]})
    np.testing.assert_array_equal(o1["pixels"], o2["pixels"])
    np.testing.assert_array_equal(o1["pixels"], a)


def test_success_predicate() -> None:
    assert T.success([100.0, 100.0], [100.0, 115.9])
    assert not T.success([100.0, 100.0], [100.0, 116.0])  # strict < 16
    assert T.success([50.0, 50.0], [59.0, 62.0])  # distance 15
    assert not T.success([50.0, 50.0], [62.0, 66.0])  # distance 20
    env = T.TwoRoomEnv(resolution=32)
    _, info = env.reset(options={"state": [50.0, 50.0], "goal_state": [59.0, 62.0]})
    assert info["success"] and info["distance"] == pytest.approx(15.0)
    with pytest.raises(ValueError, match="official"):
        T.success([0, 0], [0, 0], protocol="clear")


def test_corrected_protocol_predicates_and_pairs() -> None:
    # moderate keeps the 16 px endpoint; strict asks for 8 px on the goal's side of the wall
    assert T.success([50.0, 50.0], [59.0, 62.0], "moderate")
    assert not T.success([50.0, 50.0], [59.0, 62.0], "strict")
    assert T.success([150.0, 100.0], [155.0, 104.0], "strict")  # 6.4 px, same room
    # 6 px apart but on both sides of the wall centre line (x = 112): not arrived
    assert T.success([108.0, 49.0], [114.0, 49.0], "moderate")
    assert not T.success([108.0, 49.0], [114.0, 49.0], "strict")
    # pairs: official takes any; the CLEAR protocols a cross-room pair unsolved at the start
    assert T.pair_ok([50.0, 50.0], [52.0, 50.0], "official")
    assert not T.pair_ok([50.0, 50.0], [90.0, 50.0], "moderate")  # same room
    assert T.pair_ok([50.0, 50.0], [190.0, 50.0], "moderate")
    assert not T.pair_ok([108.0, 49.0], [114.0, 49.0], "moderate")  # solved at the start
    assert T.pair_ok([108.0, 49.0], [114.0, 49.0], "strict")  # 6 px but wrong side


def _check_path(path: list[np.ndarray]) -> None:
    """Every state free; any change of side of x = 112 happens inside the door gap."""
    for s in path:
        assert T.FREE_MIN - TOL <= s[0] <= T.FREE_MAX + TOL
        assert T.FREE_MIN - TOL <= s[1] <= T.FREE_MAX + TOL
        assert T.penetration(s) <= TOL, f"disk overlaps an obstacle at {s}"
    for p, q in zip(path[:-1], path[1:], strict=True):
        if (p[0] < T.WALL_X) != (q[0] < T.WALL_X):
            for y in (p[1], q[1]):
                assert T.DOOR_Y_MIN <= y <= T.DOOR_Y_MAX, f"crossed the wall from {p} to {q}"


_component = st.floats(-1.5, 1.5, allow_nan=False)
_push = st.tuples(_component, _component, st.integers(1, 60))  # an action held for k steps
_start = st.tuples(st.floats(21.0, 203.0), st.floats(21.0, 203.0)).filter(
    lambda s: T.is_free(s, tol=0.0)
)


@settings(max_examples=150, deadline=None)
@given(start=_start, pushes=st.lists(_push, min_size=1, max_size=12))
def test_no_tunnelling_under_random_pushes(start, pushes) -> None:
    state = T.quantize(start)
    path = [state]
    for ax, ay, k in pushes:
        for _ in range(k):
            state = T.move(state, [ax, ay])
            path.append(state)
    _check_path(path)


@settings(max_examples=60, deadline=None)
@given(
    y=st.floats(21.0, 203.0),
    side=st.sampled_from([-1.0, 1.0]),
    slant=st.floats(-1.0, 1.0),
)
def test_pushing_straight_at_the_wall(y: float, side: float, slant: float) -> None:
    """Start beside the wall and push across it (with a slant): only the door lets it through."""
    state = T.quantize([T.WALL_X + side * 30.0, y])
    path = [state]
    for _ in range(80):
        state = T.move(state, [-side, slant])
        path.append(state)
    _check_path(path)


def test_wall_blocks_and_agent_slides_into_the_door() -> None:
    state = T.quantize([60.0, 120.0])
    for _ in range(40):
        state = T.move(state, [1.0, 0.0])
    assert state[0] == pytest.approx(T.WALL_X_MIN - T.AGENT_RADIUS)  # pressed against the wall
    assert state[1] == 120.0
    # Pushing up-right slides along the wall face, round the door post and through the door.
    path = [state]
    for _ in range(60):
        state = T.move(state, [1.0, -1.0])
        path.append(state)
    _check_path(path)
    assert state[0] > T.WALL_X_MAX + T.AGENT_RADIUS


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_agent_passes_through_the_door_when_aimed(direction: float) -> None:
    env = T.TwoRoomEnv(resolution=32)
    start = [T.WALL_X - direction * 50.0, T.DOOR_Y]
    env.reset(options={"state": start, "goal_state": [T.WALL_X + direction * 50.0, T.DOOR_Y]})
    for _ in range(20):
        _, _, terminated, _, info = env.step([direction, 0.0])
        if terminated:
            break
    assert info["success"]
    assert T.room_of(env.get_state()[0]) == (1 if direction > 0 else 0)
