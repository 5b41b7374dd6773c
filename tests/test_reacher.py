"""Reacher task: the dm_control model, action repeat, exact restore, rendering, predicates."""

from __future__ import annotations

# isort: off
import torch  # noqa: F401  (torch before any MuJoCo GL context: the reverse order crashed)
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: headless EGL (Mesa)
# isort: on

import math  # noqa: E402

import gymnasium  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from intact.tasks import reacher as T  # noqa: E402
from intact.tasks.reacher import expert as E  # noqa: E402

REACHER_ID = "intact/Reacher-v0"
# A restored row re-renders to its stored frame: the largest absolute pixel difference allowed.
# The renderer reads nothing but the joint angles, so the frames are byte-identical (0).
PIXEL_TOL = 0


def _random_episode(env: T.ReacherEnv, steps: int, seed: int):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    states, frames, actions = [obs["state"]], [obs["pixels"]], []
    for _ in range(steps):
        a = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        obs, *_ = env.step(a)
        actions.append(a)
        states.append(obs["state"])
        frames.append(obs["pixels"])
    return np.stack(states), np.stack(frames), np.stack(actions)


def test_model_is_the_suite_reacher_with_the_target_hidden() -> None:
    m = T.MODEL
    shoulder = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "shoulder")
    wrist = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wrist")
    assert (shoulder, wrist) == (T.SHOULDER, T.WRIST)
    assert not m.jnt_limited[shoulder], "the shoulder is unbounded"
    assert m.jnt_limited[wrist]
    np.testing.assert_allclose(m.jnt_range[wrist], np.radians([-160.0, 160.0]))
    assert pytest.approx(math.radians(160.0)) == T.WRIST_LIMIT
    np.testing.assert_allclose(m.body("hand").pos, [0.12, 0, 0])
    np.testing.assert_allclose(m.body("finger").pos, [0.12, 0, 0])
    np.testing.assert_allclose(m.actuator_gear[:, 0], [0.05, 0.05])
    assert (T.TIMESTEP, T.ACTION_REPEAT) == (0.02, 2)
    target = m.geom("target").id
    assert not mujoco.MjvOption().geomgroup[m.geom_group[target]], "target must not be drawn"
    # The analytic fingertip is MuJoCo's finger body position.
    data = mujoco.MjData(m)
    for q in np.random.default_rng(0).uniform(-3.0, 3.0, (20, 2)):
        data.qpos[:] = q
        mujoco.mj_forward(m, data)
        np.testing.assert_allclose(T.fingertip(q), data.body("finger").xpos[:2], atol=1e-12)


def test_env_api_spaces_and_check_env() -> None:
    env = gymnasium.make(REACHER_ID, resolution=32)  # `import intact` registered it
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (4,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert isinstance(env.action_space, gymnasium.spaces.Box)
    assert env.action_space.shape == (2,)
    np.testing.assert_array_equal(env.action_space.low, [-1, -1])
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) >= {"success", "distance", "state", "goal_state", "fingertip_distance"}
    assert reward == pytest.approx(-info["distance"])
    assert terminated == info["success"] and truncated is False
    env.close()
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("resolution", [64, 224])
def test_render_shape_dtype_and_goal_not_drawn(resolution: int) -> None:
    env = T.ReacherEnv(resolution=resolution)
    o1, _ = env.reset(options={"state": [0.3, 1.2, 0, 0], "goal_state": [2.0, -1.0]})
    assert o1["pixels"].shape == (resolution, resolution, 3)
    assert o1["pixels"].dtype == np.uint8
    assert o1["pixels"].std() > 1.0, "an empty frame"
    # The goal is not drawn: changing it (or moving the hidden target) changes nothing.
    o2, _ = env.reset(options={"state": [0.3, 1.2, 0, 0], "goal_state": [-2.0, 2.5]})
    np.testing.assert_array_equal(o1["pixels"], o2["pixels"])
    target = T.MODEL.geom("target").id
    saved = T.MODEL.geom_pos[target].copy()
    try:
        T.MODEL.geom_pos[target] = [0.1, 0.1, 0.01]
        np.testing.assert_array_equal(env.render_state([0.3, 1.2]), o1["pixels"])
    finally:
        T.MODEL.geom_pos[target] = saved
    # Velocities do not show; a 0.05 rad shoulder turn (the official tolerance) does.
    np.testing.assert_array_equal(env.render_state([0.3, 1.2, 5.0, -3.0]), o1["pixels"])
    assert not np.array_equal(env.render_state([0.35, 1.2]), o1["pixels"])
    with pytest.raises(ValueError, match="resolution"):
        T.render_state([0.0, 0.0], 4)


def test_restored_rows_rerender_and_replay_exactly() -> None:
    env = T.ReacherEnv(resolution=64)
    states, frames, actions = _random_episode(env, 60, seed=3)
    fresh = T.ReacherEnv(resolution=64)
    for t in range(len(actions)):
        obs, _ = fresh.reset(options={"state": states[t]})  # a float32 dataset row
        np.testing.assert_array_equal(fresh.get_state(), states[t].astype(np.float64))
        diff = np.abs(obs["pixels"].astype(np.int16) - frames[t]).max()
        assert diff <= PIXEL_TOL, f"row {t}: re-render differs by {diff}"
        obs, *_ = fresh.step(actions[t])
        np.testing.assert_array_equal(obs["state"], states[t + 1])
    # Replaying the actions from the stored start reproduces every row (pure function).
    s = states[0]
    for t, a in enumerate(actions):
        s = T.step_state(s, a)
        np.testing.assert_array_equal(s.astype(np.float32), states[t + 1])
    # Renderer-side restore: render_state of the stored row and batch rendering agree.
    batch = T.render_states(states[:10], 64)
    np.testing.assert_array_equal(batch, frames[:10])
    np.testing.assert_array_equal(env.render_state(states[-1]), frames[-1])


def test_determinism_across_envs_and_renderers() -> None:
    a = _random_episode(T.ReacherEnv(resolution=64), 30, seed=11)
    b = _random_episode(T.ReacherEnv(resolution=64), 30, seed=11)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _random_episode(T.ReacherEnv(resolution=64), 30, seed=12)
    assert not np.array_equal(a[0], c[0])
    # A new GL context renders the same bytes.
    T.close_renderers()
    np.testing.assert_array_equal(T.render_states(a[0], 64), a[1])


def test_one_env_step_is_two_physics_steps() -> None:
    start = T.quantize([0.7, -1.1, 0.5, -2.0])
    action = np.array([0.8, -0.6], dtype=np.float32)
    data = mujoco.MjData(T.MODEL)
    data.qpos[:], data.qvel[:], data.ctrl[:] = start[:2], start[2:], action

    def read() -> np.ndarray:
        return T.quantize(np.concatenate([data.qpos, data.qvel]))

    mujoco.mj_step(T.MODEL, data)
    one = read()
    mujoco.mj_step(T.MODEL, data)
    two = read()
    np.testing.assert_array_equal(T.step_state(start, action), two)
    assert not np.allclose(T.step_state(start, action), one)
    assert data.time == pytest.approx(T.STEP_SECONDS)
    assert pytest.approx(0.04) == T.STEP_SECONDS
    env = T.ReacherEnv(resolution=32)
    env.reset(options={"state": start})
    obs, *_ = env.step(action)
    np.testing.assert_array_equal(env.get_state(), two)
    # Actions are clipped to [-1, 1].
    np.testing.assert_array_equal(T.step_state(start, [5.0, -9.0]), T.step_state(start, [1, -1]))


def test_dynamics_match_dm_control_suite() -> None:
    """Our step equals two dm_control environment steps, also with the wrist on its limit
    (warm start is off here and on in the suite; float32 rounding of our states)."""
    from dm_control import suite

    env = suite.load("reacher", "easy", task_kwargs={"random": 0})
    env.reset()
    physics = env.physics
    rng = np.random.default_rng(0)
    state = T.quantize([0.2, 2.5, 0.0, 3.0])
    worst = 0.0
    for t in range(60):
        a = np.array([rng.uniform(-1, 1), 1.0 if t < 30 else -1.0], dtype=np.float32)
        with physics.reset_context():
            physics.data.qpos[:] = state[:2]
            physics.data.qvel[:] = state[2:]
        for _ in range(T.ACTION_REPEAT):
            env.step(a)
        ref = np.concatenate([physics.data.qpos, physics.data.qvel])
        state = T.step_state(state, a)
        worst = max(worst, float(np.abs(ref - state).max()))
        if t == 29:
            assert state[T.WRIST] > T.WRIST_LIMIT - 0.01, "the wrist was pushed to its limit"
    assert worst < 1e-5


def test_predicates_on_hand_built_cases() -> None:
    off, mod, strict = "official", "moderate", "strict"
    g = [0.0, 0.0]
    assert T.success([0.049, -0.049], g, off) and T.success([0.049, -0.049], g, mod)
    assert not T.success([0.051, 0.0], g, off) and not T.success([0.0, 0.051], g, mod)
    # The shoulder is periodic under every protocol: 0 and 2 pi are the same pose.
    for p in T.PROTOCOLS:
        assert T.success([2.0 * math.pi, 0.3], [0.0, 0.3], p)
        assert T.success([-math.pi + 0.01, 0.3], [math.pi - 0.02, 0.3], p)
    # Wrist at +3.13 vs -3.13 rad (beyond the +/-2.79 rad range, so only by hand): 0.023 rad
    # apart round the circle (official success) but 6.26 rad apart as angles (moderate fails).
    s, goal = [0.5, 3.13], [0.5, -3.13]
    assert T.success(s, goal, off) and not T.success(s, goal, mod)
    assert T.distance(s, goal, off) == pytest.approx(2 * math.pi - 6.26)
    assert T.distance(s, goal, mod) == pytest.approx(6.26)
    assert T.success(s, goal, strict)  # the fingertips nearly coincide
    # Within the range the distances differ (+/-2.7: 0.88 rad vs 5.4 rad) but neither succeeds.
    s, goal = [0.0, 2.7], [0.0, -2.7]
    assert T.distance(s, goal, off) == pytest.approx(2 * math.pi - 5.4)
    assert T.distance(s, goal, mod) == pytest.approx(5.4)
    # Strict: the mirrored elbow reaches the same fingertip with different joints.
    s, goal = [0.3, 1.0], [1.3, -1.0]
    assert T.fingertip_distance(s, goal) < 1e-12
    assert T.success(s, goal, strict) and not T.success(s, goal, off)
    # Strict fails where the joints pass: 0.049 rad at the shoulder of a straight arm = 1.2 cm.
    s = [0.049, 0.0]
    assert T.success(s, g, off) and not T.success(s, g, strict)
    assert T.fingertip_distance(s, g) == pytest.approx(0.24 * 2 * math.sin(0.0245))
    assert T.success([0.0, 0.0], [0.0, 0.0], strict) and not T.success([0.05, 0.0], g, strict)
    # Velocities are ignored; unknown protocols are rejected.
    assert T.success([0.0, 0.0, 9.0, -9.0], g, off)
    with pytest.raises(ValueError, match="protocol"):
        T.success(g, g, "lenient")
    assert T.HOLDS == {"official": 1, "moderate": 1, "strict": 2}
    assert T.ReacherEnv.HOLDS is T.HOLDS and T.ReacherEnv.PROTOCOLS == T.PROTOCOLS
    # Pair rule: official keeps initially solved pairs, the CLEAR protocols drop them.
    assert T.pair_ok([0.0, 0.0], [0.01, 0.0], "official")
    assert not T.pair_ok([0.0, 0.0], [0.01, 0.0], "moderate")
    assert not T.pair_ok([0.0, 0.0], [0.01, 0.0], "strict")
    assert T.pair_ok([0.0, 0.0], [0.5, 0.0], "moderate") and T.pair_ok(
        [0.3, 1.0], [0.3, 1.2], "strict"
    )


def test_official_and_moderate_agree_on_reachable_states() -> None:
    """The historical wrist wrapping cannot change a per-step verdict inside the joint range."""
    rng = np.random.default_rng(0)
    lim = T.WRIST_LIMIT + T.WRIST_SLACK
    s = np.stack([rng.uniform(-10, 10, 5000), rng.uniform(-lim, lim, 5000)], axis=1)
    g = s + rng.normal(0.0, 0.04, s.shape)
    g[:, 1] = np.clip(g[:, 1], -lim, lim)
    g[::2, 1] = -g[::2, 1]  # include far-apart wrists on both sides of the stop
    pairs = zip(s, g, strict=True)
    verdicts = {(T.success(a, b, "official"), T.success(a, b, "moderate")) for a, b in pairs}
    assert verdicts == {(True, True), (False, False)}
    # Reachable: held full torques (the hardest push on the stop) stay within the slack.
    widest = T.WRIST_LIMIT + T.WRIST_SLACK
    assert widest < math.pi - T.JOINT_TOL / 2
    worst = 0.0
    for _ in range(20):
        state = T.sample_configuration(rng)
        for t in range(150):
            if t % 15 == 0:
                action = rng.choice([-1.0, 1.0], 2)
            state = T.step_state(state, action)
            worst = max(worst, abs(state[T.WRIST]) - T.WRIST_LIMIT)
    assert 0.05 < worst < T.WRIST_SLACK


def test_holds_terminate_the_env_per_protocol() -> None:
    """info["success"] is the per-step predicate; terminated waits for HOLDS hits."""
    start = T.quantize([1.0, -0.5, 3.0, 0.0])  # swinging through the goal
    goal = T.step_state(start, [0.0, 0.0])
    for protocol, terminates in (("official", True), ("moderate", True), ("strict", False)):
        env = T.ReacherEnv(resolution=32, protocol=protocol)
        _, info = env.reset(options={"state": start, "goal_state": goal})
        assert not info["success"] and info["hold"] == 0
        _, _, terminated, _, info = env.step([0.0, 0.0])
        assert info["success"] and info["hold"] == 1 and terminated is terminates
        _, _, terminated, _, info = env.step([0.0, 0.0])  # swung past the goal
        assert not info["success"] and info["hold"] == 0 and not terminated
    env = T.ReacherEnv(resolution=32, protocol="strict")
    _, info = env.reset(options={"state": goal[:2], "goal_state": goal})  # at rest on the goal
    assert info["success"] and info["hold"] == 1
    _, _, terminated, _, info = env.step([0.0, 0.0])
    assert info["hold"] == 2 and terminated


def test_invalid_inputs_and_truncation() -> None:
    env = T.ReacherEnv(resolution=32, max_episode_steps=2)
    env.reset(seed=0)
    assert [env.step([0.0, 0.0])[3] for _ in range(2)] == [False, True]
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    with pytest.raises(ValueError, match="2-D"):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="range"):
        env.reset(options={"state": [0.0, 3.2, 0.0, 0.0]})
    with pytest.raises(ValueError, match="state"):
        env.set_state([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="protocol"):
        T.ReacherEnv(protocol="clear")


def test_sample_task_and_policies() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        start, goal = E.sample_task(rng)
        assert start.shape == goal.shape == (4,)
        assert not T.success(start, goal) and T.is_valid(start, 0.0) and T.is_valid(goal, 0.0)
        np.testing.assert_array_equal(start[2:], 0.0)
    a, b = E.sample_task(np.random.default_rng(5)), E.sample_task(np.random.default_rng(5))
    np.testing.assert_array_equal(np.concatenate(a), np.concatenate(b))
    # Random policy: uniform torques, goal ignored, full-length untargeted episodes.
    ep = E.rollout(a[0], None, np.random.default_rng(1), E.RandomPolicy(), max_steps=200)
    assert ep.states.shape == (201, 4) and ep.actions.shape == (200, 2)
    assert ep.actions.dtype == np.float32 and np.abs(ep.actions).max() <= 1.0
    assert ep.actions.min() < -0.9 and ep.actions.max() > 0.9 and not ep.success
    # The rollout's states are exactly those of the env.
    env = T.ReacherEnv(resolution=32)
    env.reset(options={"state": ep.states[0]})
    for t in range(20):
        env.step(ep.actions[t])
        np.testing.assert_array_equal(env.get_state(), ep.states[t + 1])
    # The PD expert reaches its goals within the official 50-step budget.
    for _ in range(20):
        start, goal = E.sample_task(rng)
        ep = E.rollout(start, goal, rng, E.ReacherExpert(), max_steps=50, stop_on_success=True)
        assert ep.success and ep.first_hit == ep.num_actions
        assert T.success(ep.states[-1], goal)
