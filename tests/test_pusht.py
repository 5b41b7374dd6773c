"""PushT task: exact restore, deterministic rendering and stepping, success, walls, expert."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
import torch  # noqa: F401  (imported before any rendering context, as for the MuJoCo tasks)
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from intact.tasks import pusht as P
from intact.tasks.pusht import expert as X

PUSHT_ID = "intact/PushT-v0"


def _contact_trajectory(steps: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """States and actions of the (noisy) expert: pushes, so rows carry block velocities."""
    rng = np.random.default_rng(seed)
    start, goal = X.sample_task(rng)
    expert = X.PushTExpert()
    expert.reset()
    states, actions = [start], []
    s = start
    for _ in range(steps):
        a = expert.act(s, goal, rng)
        s = P.move(s, a)
        states.append(s)
        actions.append(a)
    return np.stack(states), np.stack(actions)


def test_constants_match_the_reference_geometry() -> None:
    assert P.WORLD_SIZE == 512.0 and P.AGENT_RADIUS == 15.0
    assert (P.KP, P.KV, P.DT, P.SUBSTEPS, P.ACTION_SCALE) == (100.0, 20.0, 0.01, 10, 100.0)
    assert (P.FLOOR_MIN, P.FLOOR_MAX, P.AGENT_MIN, P.AGENT_MAX) == (7.0, 504.0, 22.0, 489.0)
    assert P.BAR == (-60.0, 0.0, 60.0, 30.0) and P.STEM == (-15.0, 30.0, 15.0, 120.0)
    assert P.SUCCESS_RADIUS == 20.0 and math.isclose(P.SUCCESS_ANGLE, math.pi / 9)
    assert P.STRICT_RADIUS == 10.0 and math.isclose(P.STRICT_ANGLE, math.radians(10))
    assert P.HOLDS == {"official": 1, "moderate": 1, "strict": 3}


def test_env_api_spaces_and_checker() -> None:
    env = P.PushTEnv(resolution=32)
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (P.STATE_DIM,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert not info["success"]  # sampled pairs are never solved at the start
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) >= {"success", "distance", "hold", "angle_error", "state", "goal_state"}
    assert reward == pytest.approx(-info["distance"])
    assert terminated == info["success"] and truncated is False
    with pytest.raises(ValueError, match="protocol"):
        P.PushTEnv(protocol="nope")


def test_gymnasium_make() -> None:
    env = gymnasium.make(PUSHT_ID, resolution=32)  # `import intact` registered it
    obs, _ = env.reset(seed=1)
    assert obs["pixels"].shape == (32, 32, 3)
    env.close()
    check_env(gymnasium.make(PUSHT_ID, resolution=32).unwrapped, skip_render_check=False)


def test_set_state_get_state_round_trip() -> None:
    states, _ = _contact_trajectory(30)
    moving = states[np.abs(states[:, 7:10]).sum(axis=1) > 0]
    assert len(moving) > 0, "the expert's pushes leave the block with velocities"
    env = P.PushTEnv(resolution=32)
    for s in np.concatenate([states, moving]):
        stored = s.astype(np.float32)  # what a dataset keeps
        env.set_state(stored)
        np.testing.assert_array_equal(env.get_state(), stored.astype(np.float64))
        np.testing.assert_array_equal(P.quantize(env.get_state()), env.get_state())
    # A 7-element state is a block at rest; angles are wrapped into [-pi, pi).
    env.set_state([100.0, 120.0, 1.0, -2.0, 250.0, 260.0, 3.0 * math.pi])
    s = env.get_state()
    assert s.shape == (P.STATE_DIM,) and np.all(s[7:] == 0.0)
    assert s[P.BLOCK_ANGLE] == pytest.approx(-math.pi, abs=1e-6)
    for angle in (math.pi, -math.pi, P.PI32, 7.5, -100.0, 1e-9):
        q = P.quantize([30.0, 30.0, 0.0, 0.0, 250.0, 250.0, angle])[P.BLOCK_ANGLE]
        assert -P.PI32 <= q < P.PI32
        assert math.cos(q) == pytest.approx(math.cos(angle), abs=1e-6)
        assert P.quantize([30.0, 30.0, 0.0, 0.0, 250.0, 250.0, q])[P.BLOCK_ANGLE] == q
    with pytest.raises(ValueError, match="outside"):
        env.set_state([5.0, 100.0, 0.0, 0.0, 250.0, 250.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        env.set_state([np.nan] * 10)
    lewm = P.to_lewm_state(s)
    assert lewm.shape == (7,) and 0.0 <= lewm[4] < 2.0 * math.pi
    back = P.from_lewm_state(lewm)
    np.testing.assert_allclose(back[:6], s[:6], atol=1e-5)
    assert P.angle_error(back, s) < 1e-5


def test_stepping_from_a_restored_row_replays_exactly() -> None:
    states, actions = _contact_trajectory(40, seed=3)
    env = P.PushTEnv(resolution=32)
    env.reset(options={"state": states[0], "goal_state": states[-1]})
    rows = [env.get_state()]
    for a in actions:
        env.step(a)
        rows.append(env.get_state())
    np.testing.assert_array_equal(np.stack(rows), states)  # env.step == move
    # Restore every 7th float32 row in a fresh env and replay the stored actions.
    other = P.PushTEnv(resolution=32)
    for k in range(0, len(actions), 7):
        other.reset(options={"state": states[k].astype(np.float32), "goal_state": states[-1]})
        for j in range(k, min(k + 5, len(actions))):
            other.step(actions[j])
            np.testing.assert_array_equal(other.get_state(), states[j + 1])
    # Stepping the same state twice gives the same bits.
    np.testing.assert_array_equal(P.move(states[10], actions[10]), P.move(states[10], actions[10]))


def test_restoring_a_row_rerenders_the_stored_frame() -> None:
    env = P.PushTEnv(resolution=64)
    obs, _ = env.reset(seed=5)
    states, actions = _contact_trajectory(25, seed=5)
    env.reset(options={"state": states[0], "goal_state": states[-1]})
    fresh = P.PushTEnv(resolution=64)
    for a in actions:
        obs, *_ = env.step(a)
        np.testing.assert_array_equal(P.render_state(obs["state"], 64), obs["pixels"])
        fresh.set_state(obs["state"])
        np.testing.assert_array_equal(fresh.render(), obs["pixels"])
    batch = P.render_states(states[:9], 48)
    for s, frame in zip(states[:9], batch, strict=True):
        np.testing.assert_array_equal(P.render_state(s, 48), frame)


@pytest.mark.parametrize("resolution", [64, 224])
def test_render_draws_block_and_agent_but_not_the_goal(resolution: int) -> None:
    s = P.make_state((100.0, 400.0), (256.0, 200.0, 0.4))
    frame = P.render_state(s, resolution)
    assert frame.shape == (resolution, resolution, 3) and frame.dtype == np.uint8
    bg = P.background(resolution)
    assert (frame != bg).any(axis=2).sum() > 0.02 * resolution**2
    # The T's centre of gravity is block-coloured, the agent's centre agent-coloured.
    scale = P.WORLD_SIZE / resolution
    cx, cy = P.block_cog(s) / scale
    np.testing.assert_array_equal(frame[int(cy), int(cx)], P.BLOCK_RGB)
    np.testing.assert_array_equal(frame[int(400 / scale), int(100 / scale)], P.AGENT_RGB)
    nudged = P.render_state(P.make_state((101.0, 400.0), (256.0, 200.0, 0.4)), resolution)
    assert not np.array_equal(frame, nudged), "sub-pixel motion must change the frame"
    env = P.PushTEnv(resolution=resolution)
    o1, _ = env.reset(options={"state": s, "goal_state": P.make_state((50, 50), (300, 300, 1))})
    o2, _ = env.reset(options={"state": s, "goal_state": P.make_state((60, 60), (200, 250, 2))})
    np.testing.assert_array_equal(o1["pixels"], o2["pixels"])
    np.testing.assert_array_equal(o1["pixels"], frame)


def _pair(agent_offset=(0.0, 0.0), block_offset=(0.0, 0.0), angle=0.0, goal_angle=0.0):
    goal = P.make_state((100.0, 100.0), (250.0, 250.0, goal_angle))
    state = P.make_state(
        (100.0 + agent_offset[0], 100.0 + agent_offset[1]),
        (250.0 + block_offset[0], 250.0 + block_offset[1], angle),
    )
    return state, goal


def test_success_predicates_on_hand_built_cases() -> None:
    ok = P.success
    # Official: the (agent, block) position vector within 20 px, angle within pi/9.
    assert ok(*_pair(agent_offset=(0.0, 19.9)))
    assert not ok(*_pair(agent_offset=(0.0, 20.0)))
    assert not ok(*_pair(agent_offset=(12.0, 0.0), block_offset=(0.0, 16.0)))  # norm 20
    assert ok(*_pair(agent_offset=(11.0, 0.0), block_offset=(0.0, 16.0)))  # norm 19.4
    assert ok(*_pair(angle=math.pi / 9 - 1e-3))
    assert not ok(*_pair(angle=math.pi / 9 + 1e-3))
    # Angle errors wrap around +-pi.
    assert ok(*_pair(angle=math.pi - 0.05, goal_angle=-math.pi + 0.05))
    assert ok(*_pair(angle=-3.1, goal_angle=3.1))
    assert not ok(*_pair(angle=math.pi - 0.2, goal_angle=-math.pi + 0.2))  # 0.4 > pi/9
    assert P.angle_error(*_pair(angle=3.0, goal_angle=-3.0)) == pytest.approx(2 * math.pi - 6)
    # Position inside but angle outside, and the reverse.
    assert not ok(*_pair(agent_offset=(1.0, 1.0), angle=0.5))
    assert not ok(*_pair(block_offset=(30.0, 0.0), angle=0.01))
    # Moderate keeps the official per-step predicate (the corrections are evaluator-side).
    for case in ((0.0, 19.9), (0.0, 20.0), (15.0, 15.0)):
        pair = _pair(agent_offset=case)
        assert ok(*pair, "moderate") == ok(*pair, "official")
    # Strict: the T only, < 10 px and < 10 degrees.
    assert ok(*_pair(agent_offset=(200.0, 200.0), block_offset=(9.9, 0.0)), "strict")
    assert not ok(*_pair(block_offset=(6.0, 8.0)), "strict")  # 10 px
    assert ok(*_pair(angle=math.radians(9.9)), "strict")
    assert not ok(*_pair(angle=math.radians(10.1)), "strict")
    assert ok(*_pair(angle=math.radians(15.0)), "official")
    assert ok(*_pair(angle=-math.pi + 0.05, goal_angle=math.pi - 0.05), "strict")
    with pytest.raises(ValueError, match="official"):
        P.success(*_pair(), protocol="clear")


def test_pair_filters_drop_initially_solved_pairs_for_clear_protocols() -> None:
    solved = _pair(agent_offset=(3.0, 0.0))
    t_only = _pair(agent_offset=(300.0, 0.0), block_offset=(2.0, 0.0))  # strict-solved only
    open_pair = _pair(block_offset=(80.0, 0.0), angle=1.0)
    assert all(P.pair_ok(*p, "official") for p in (solved, t_only, open_pair))
    assert not P.pair_ok(*solved, "moderate") and P.pair_ok(*t_only, "moderate")
    assert not P.pair_ok(*t_only, "strict") and P.pair_ok(*open_pair, "strict")
    assert P.PushTEnv.HOLDS["strict"] == 3


def test_strict_env_terminates_after_the_hold() -> None:
    goal = P.make_state((100.0, 100.0), (250.0, 250.0, 0.0))
    start = P.make_state((450.0, 450.0), (252.0, 251.0, 0.05))  # solved for the T only
    env = P.PushTEnv(resolution=32, protocol="strict")
    _, info = env.reset(options={"state": start, "goal_state": goal})
    assert info["success"] and info["hold"] == 1
    out = [env.step([0.0, 0.0]) for _ in range(2)]
    assert [o[4]["hold"] for o in out] == [2, 3]
    assert [o[2] for o in out] == [False, True]
    official = P.PushTEnv(resolution=32)
    _, info = official.reset(options={"state": start, "goal_state": goal})
    assert not info["success"]  # the agent is far from its goal position


def test_pd_controller_and_a_straight_push() -> None:
    s = P.make_state((256.0, 450.0), (256.0, 200.0, 0.0))
    s1 = P.move(s, [0.0, -1.0])
    assert 25.0 < 450.0 - s1[1] < 35.0  # critically damped PD: ~26 % of 100 px in 0.1 s
    for _ in range(6):  # push the stem's end straight up, through the centre of gravity
        s1 = P.move(s1, [0.0, -1.0])
    assert s1[5] < 190.0, "the block is pushed"
    assert abs(s1[P.BLOCK_ANGLE]) < 1e-3 and abs(s1[4] - 256.0) < 1e-3


_action = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.integers(1, 15))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), pushes=st.lists(_action, min_size=1, max_size=6))
def test_agent_and_block_never_leave_the_world(seed: int, pushes) -> None:
    s = P.sample_state(np.random.default_rng(seed))
    for ax, ay, k in pushes:
        for _ in range(k):
            s = P.move(s, [ax, ay])
            assert P.agent_in_world(s, tol=1e-3)
            assert P.block_in_world(s, margin=-(P.WALL_TOLERANCE + 1e-3))


def test_agent_pressing_the_block_into_a_wall_stays_out_of_it() -> None:
    s = P.make_state((256.0, 300.0), (256.0, 60.0, 0.0))  # stem end at y = 180
    for _ in range(40):
        s = P.move(s, [0.0, -1.0])
        assert P.block_in_world(s, margin=-(P.WALL_TOLERANCE + 1e-3))
        assert P.agent_gap(s) > -P.MAX_PENETRATION - 1.0


def test_sample_task_pairs_are_valid() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        start, goal = X.sample_task(rng)
        for s in (start, goal):
            assert P.block_in_world(s, margin=P.BLOCK_MARGIN - 1e-3)
            assert P.agent_gap(s) >= P.AGENT_GAP - 1e-3 and P.agent_in_world(s, tol=0.0)
        assert not P.success(start, goal)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_expert_reaches_the_goal_on_fixed_seeds(seed: int) -> None:
    rng = np.random.default_rng([seed, 0, 0])
    start, goal = X.sample_task(rng)
    roll = X.rollout(start, goal, rng, X.PushTExpert(), max_steps=X.DEFAULT_MAX_STEPS)
    assert roll.success, f"the expert failed seed {seed} in {roll.num_actions} steps"
    assert roll.states.shape == (roll.num_actions + 1, P.STATE_DIM)
    assert roll.actions.dtype == np.float32 and np.all(np.abs(roll.actions) <= 1.0)
    # The rollout's states are exactly what the env produces from the same actions.
    np.testing.assert_array_equal(P.rollout_states(start, roll.actions), roll.states)
    assert P.success(roll.states[-1], goal)
    assert P.block_error(roll.states[-1], goal) < X.BLOCK_TOLERANCE * X.REOPEN_FACTOR


def test_expert_geometry_and_pd_model() -> None:
    # Segments through the T are blocked, segments around it are clear (body frame).
    through = X.segments_clear(np.array([[0.0, -80.0]]), np.array([[0.0, 200.0]]))
    around = X.segments_clear(np.array([[-120.0, -80.0]]), np.array([[120.0, -80.0]]))
    assert not through[0] and around[0]
    assert not X.inside_obstacle(X.NODES).any() and not X.inside_obstacle(X.PRE).any()
    assert np.all(P.distance_to_t(X.TOUCH) >= P.AGENT_RADIUS - 1e-6)
    # The expert's PD model predicts free motion exactly (up to float32 state rounding).
    a_, b_ = X._pd_response(2)
    s = P.make_state((100.0, 100.0), (400.0, 400.0, 0.0), agent_vel=(120.0, -60.0))
    action = np.array([0.3, 0.2], dtype=np.float32)
    target = s[:2] + 100.0 * action.astype(np.float64)
    predicted = target + a_ * (s[:2] - target) + b_ * s[2:4]
    s1 = P.move(s, action)
    s2 = P.move(s1, (target - s1[:2]) / 100.0)  # the same PD target for the second step
    np.testing.assert_allclose(s2[:2], predicted, atol=1e-3)
