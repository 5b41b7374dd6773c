"""Cube task (OGBench cube-single): restore, determinism, rendering, predicates, the oracle."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402, F401  (torch must be loaded before any MuJoCo GL context)
from gymnasium.utils.env_checker import check_env  # noqa: E402

pytest.importorskip("mujoco")
pytest.importorskip("ogbench")

from intact.tasks import cube as C  # noqa: E402
from intact.tasks.cube import expert as E  # noqa: E402

CUBE_ID = "intact/Cube-v0"
RES = 32  # small frames keep the tests fast; 64 and 224 are checked once


@pytest.fixture(scope="module")
def env() -> C.CubeEnv:
    return C.CubeEnv(resolution=RES)


def _with_cube(state: np.ndarray, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    s = np.array(state, dtype=np.float64)
    s[C.CUBE_POS] = pos
    s[C.CUBE_QUAT] = quat
    return C.quantize(s)


def _pose(pos, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([np.asarray(pos, float), np.asarray(quat, float)])


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_spaces_step_and_gymnasium_checks(env: C.CubeEnv) -> None:
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (RES, RES, 3) and obs["pixels"].dtype == np.uint8
    assert obs["state"].shape == (C.STATE_DIM,) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (5,)
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) >= {"success", "distance", "orientation_error", "state", "goal_state"}
    assert reward == pytest.approx(-info["distance"])
    assert terminated == info["success"] and truncated is False
    made = gymnasium.make(CUBE_ID, resolution=RES)  # `import intact` registered it
    check_env(made.unwrapped, skip_render_check=False)
    assert made.reset(seed=1)[0]["pixels"].shape == (RES, RES, 3)
    made.close()


def test_reset_restores_pairs_exactly_and_is_seeded(env: C.CubeEnv) -> None:
    start, goal = C.sample_pair(np.random.default_rng(5))
    _, info = env.reset(options={"state": start.astype(np.float32), "goal_state": goal})
    got = env.get_state()
    np.testing.assert_array_equal(got[: C.TARGET_POS.start], start[: C.TARGET_POS.start])
    # The goal's cube pose is the target, and the goal is kept as given.
    np.testing.assert_array_equal(got[C.TARGET_POS], goal[C.CUBE_POS])
    np.testing.assert_array_equal(got[C.TARGET_QUAT], goal[C.CUBE_QUAT])
    np.testing.assert_array_equal(info["goal_state"], goal)
    assert info["distance"] == pytest.approx(C.distance(start, goal))
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(a["state"], b["state"])
    np.testing.assert_array_equal(a["pixels"], b["pixels"])
    c, _ = env.reset(seed=8)
    assert not np.array_equal(a["state"], c["state"])


def test_replay_from_a_stored_row_is_bit_exact(env: C.CubeEnv) -> None:
    """Stored float32 rows restore exactly; replaying stored actions gives the same rows and
    the same frames, and render_state re-renders a stored row to its frame byte for byte."""
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    goal = env.get_goal_state()
    rows, frames = [obs["state"]], [obs["pixels"]]
    actions = rng.uniform(-1, 1, size=(14, 5)).astype(np.float32)
    for a in actions:
        obs, *_ = env.step(a)
        rows.append(obs["state"])
        frames.append(obs["pixels"])
        np.testing.assert_array_equal(env.render_state(obs["state"]), obs["pixels"])
    before = env.get_state()
    env.render_state(rows[2])  # rendering another state leaves the env alone
    np.testing.assert_array_equal(env.get_state(), before)
    other = C.CubeEnv(resolution=RES)
    other.reset(options={"state": rows[4], "goal_state": goal})
    for k in range(4, len(actions)):
        o, *_ = other.step(actions[k])
        np.testing.assert_array_equal(o["state"], rows[k + 1])
        np.testing.assert_array_equal(o["pixels"], frames[k + 1])


def test_fresh_envs_are_deterministic() -> None:
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(10, 5))
    runs = []
    for _ in range(2):
        e = C.CubeEnv(resolution=RES)
        o, _ = e.reset(seed=11)
        states, frames = [o["state"]], [o["pixels"]]
        for a in actions:
            o, *_ = e.step(a)
            states.append(o["state"])
            frames.append(o["pixels"])
        runs.append((np.stack(states), np.stack(frames)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("resolution", [64, 224])
def test_render_resolutions_and_what_is_drawn(resolution: int) -> None:
    start, goal = C.sample_pair(np.random.default_rng(2))
    frame = C.render_state(start, resolution)
    assert frame.shape == (resolution, resolution, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0, "the scene must be visible"
    moved = _with_cube(start, start[C.CUBE_POS] + np.array([0.05, 0.05, 0.0]))
    assert not np.array_equal(C.render_state(moved, resolution), frame)
    # The target pose is not drawn: the frame depends on the bodies only.
    retarget = start.copy()
    retarget[C.TARGET_POS] = [0.5, 0.2, 0.02]
    np.testing.assert_array_equal(C.render_state(retarget, resolution), frame)
    e = C.CubeEnv(resolution=resolution)
    o, _ = e.reset(options={"state": start, "goal_state": goal})
    np.testing.assert_array_equal(o["pixels"], frame)
    np.testing.assert_array_equal(e.render(), frame)
    np.testing.assert_array_equal(C.render_states(np.stack([start, start]), resolution)[1], frame)


def test_rendering_is_tuned_for_cpus() -> None:
    quality = C.engine().model.vis.quality
    assert (quality.shadowsize, quality.offsamples) == (0, 0)


def test_the_24_cube_rotations_form_a_group() -> None:
    q = C.CUBE_ROTATIONS
    assert q.shape == (24, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    # Distinct rotations (q and -q are the same rotation).
    gram = np.abs(q @ q.T)
    assert np.all(gram[~np.eye(24, dtype=bool)] < 1.0 - 1e-9)
    # Closed: every product is one of the 24.
    prod = C.quat_mul(q[:, None, :], q[None, :, :]).reshape(-1, 4)
    assert np.all(np.abs(prod @ q.T).max(axis=1) > 1.0 - 1e-9)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_orientation_error_modulo_the_cube_symmetries(axis: int) -> None:
    rng = np.random.default_rng(axis)
    e = np.eye(3)[axis]
    for _ in range(5):
        goal = _random_quat(rng)
        for k in (1, 2, 3, -1):  # quarter, half and three-quarter turns about a face axis
            q = C.quat_mul(goal, C.axis_angle_quat(e, k * math.pi / 2))
            assert C.orientation_error(q, goal) == pytest.approx(0.0, abs=1e-6)
        for angle, want in ((30.0, 30.0), (-30.0, 30.0), (120.0, 30.0), (45.0, 45.0)):
            q = C.quat_mul(goal, C.axis_angle_quat(e, math.radians(angle)))
            assert C.orientation_error(q, goal) == pytest.approx(want, abs=1e-6)
            assert C.orientation_error(goal, q) == pytest.approx(want, abs=1e-6)
    # A cube on the table yawed by 80 degrees is 10 degrees from the unrotated goal.
    yawed = C.axis_angle_quat([0, 0, 1], math.radians(80.0))
    assert C.orientation_error(yawed, [1, 0, 0, 0]) == pytest.approx(10.0, abs=1e-6)


def test_orientation_error_vertex_edge_and_bounds() -> None:
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    diag = C.axis_angle_quat([1, -1, 1], 2 * math.pi / 3)
    edge = C.axis_angle_quat([0, 1, 1], math.pi)
    assert C.orientation_error(diag, ident) == pytest.approx(0.0, abs=1e-6)
    assert C.orientation_error(edge, ident) == pytest.approx(0.0, abs=1e-6)
    assert C.orientation_error(-ident, ident) == pytest.approx(0.0, abs=1e-6)
    rng = np.random.default_rng(9)
    # No orientation is farther than ~62.8 degrees from a cube symmetry.
    worst = max(C.orientation_error(_random_quat(rng), ident) for _ in range(300))
    assert 30.0 < worst <= 62.81


def test_success_predicates_by_protocol() -> None:
    goal = _pose([0.4, 0.0, 0.02])
    turned = C.axis_angle_quat([0, 0, 1], math.pi / 2)
    assert C.success(_pose([0.44, 0.0, 0.02]), goal)  # 4 cm: OGBench's <=
    assert not C.success(_pose([0.4401, 0.0, 0.02]), goal)
    assert C.success(_pose([0.4, 0.039, 0.02], C.axis_angle_quat([1, 0, 0], 1.0)), goal)
    for s in (_pose([0.43, 0.0, 0.02]), _pose([0.45, 0.0, 0.02])):
        assert C.success(s, goal, "moderate") == C.success(s, goal, "official")
    assert C.success(_pose([0.42, 0.02, 0.02], turned), goal, "strict")  # 2.8 cm, 0 deg
    assert not C.success(_pose([0.431, 0.0, 0.02]), goal, "strict")  # 3.1 cm
    small = C.axis_angle_quat([0, 0, 1], math.radians(14.0))
    large = C.axis_angle_quat([0, 0, 1], math.radians(16.0))
    assert C.success(_pose([0.41, 0.0, 0.02], small), goal, "strict")
    assert not C.success(_pose([0.41, 0.0, 0.02], large), goal, "strict")
    assert C.success(_pose([0.41, 0.0, 0.02], large), goal, "official")
    assert (C.HOLD_STEPS["strict"], C.HOLD_STEPS["official"]) == (3, 1)
    assert C.DROPS_INITIALLY_SOLVED["moderate"] and not C.DROPS_INITIALLY_SOLVED["official"]
    with pytest.raises(ValueError, match="official, moderate, strict"):
        C.success(goal, goal, protocol="lenient")
    # Full states and bare poses agree.
    start, g = C.sample_pair(np.random.default_rng(4))
    assert C.distance(start, g) == pytest.approx(C.distance(C.cube_pose(start), C.cube_pose(g)))


def test_env_uses_its_protocol() -> None:
    start, goal = C.sample_pair(np.random.default_rng(6))
    near = _with_cube(
        start, goal[C.CUBE_POS] + [0.035, 0.0, 0.0], C.axis_angle_quat([0, 0, 1], 0.1)
    )
    goal_q = goal[C.CUBE_QUAT]
    official = C.CubeEnv(resolution=RES, protocol="official")
    strict = C.CubeEnv(resolution=RES, protocol="strict")
    _, i1 = official.reset(options={"state": near, "goal_state": goal})
    _, i2 = strict.reset(options={"state": near, "goal_state": goal})
    assert i1["success"] and not i2["success"]
    assert i1["distance"] == pytest.approx(0.035, abs=1e-6)
    assert i2["orientation_error"] == pytest.approx(
        C.orientation_error(near[C.CUBE_QUAT], goal_q), abs=1e-9
    )
    with pytest.raises(ValueError, match="protocol"):
        C.CubeEnv(protocol="historical")


def test_invalid_inputs_are_rejected(env: C.CubeEnv) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="5-D"):
        env.step([0.0, 0.0])
    with pytest.raises(ValueError, match="75 values"):
        env.set_state(np.zeros(41))
    bad = env.get_state()
    bad[C.CUBE_QUAT] = 0.0
    with pytest.raises(ValueError, match="quaternion"):
        env.set_state(bad)
    env.reset(seed=0)
    trunc = C.CubeEnv(resolution=RES, max_episode_steps=2)
    trunc.reset(seed=0)
    assert [trunc.step(np.zeros(5))[3] for _ in range(2)] == [False, True]


def test_make_state_from_qpos_and_qvel() -> None:
    start, _ = C.sample_pair(np.random.default_rng(3))
    s = C.make_state(start[C.QPOS], start[C.QVEL], start[C.TARGET_POS], start[C.TARGET_QUAT])
    np.testing.assert_array_equal(s[C.QPOS], start[C.QPOS])
    np.testing.assert_array_equal(s[C.WARMSTART], 0.0)
    np.testing.assert_array_equal(C.render_state(s, RES), C.render_state(start, RES))


@pytest.mark.parametrize("seed", [0, 1])
def test_oracle_reaches_the_goal(seed: int) -> None:
    rng = np.random.default_rng([2024, seed])
    start, goal = E.sample_task(rng)
    assert not C.success(start, goal)
    ep = E.rollout(start, goal, rng, E.CubeExpert(noise=E.DEFAULT_NOISE))
    assert ep.reached and ep.success
    assert ep.states.shape == (ep.num_actions + 1, C.STATE_DIM)
    assert ep.actions.dtype == np.float32 and np.all(np.abs(ep.actions) <= 1.0)
    assert ep.num_actions < E.DEFAULT_MAX_STEPS
    assert C.success(ep.states[ep.first_hit], goal)
    assert not any(C.success(s, goal) for s in ep.states[: ep.first_hit])
    # The rollout's states are exactly those CubeEnv.step produces from its actions.
    e = C.CubeEnv(resolution=RES)
    e.reset(options={"state": ep.states[0].astype(np.float32), "goal_state": goal})
    for k in range(0, ep.num_actions, 7):
        e.set_state(ep.states[k].astype(np.float32))
        e.simulate(ep.actions[k])
        np.testing.assert_array_equal(e.get_state(), ep.states[k + 1])
    again = E.rollout(start, goal, np.random.default_rng([2024, seed]), until="success")
    first = E.rollout(start, goal, np.random.default_rng([2024, seed]), until="success")
    np.testing.assert_array_equal(again.actions, first.actions)
    assert again.success and again.num_actions == again.first_hit


def test_expert_is_seeded_and_noise_follows_ogbench() -> None:
    start, goal = C.sample_pair(np.random.default_rng(8))
    acts = []
    for _ in range(2):
        ex = E.CubeExpert()
        rng = np.random.default_rng(3)
        ex.begin(rng)
        acts.append(np.stack([ex(start, goal, rng) for _ in range(3)]))
        assert 0.0 <= ex.xi <= E.DEFAULT_NOISE
    np.testing.assert_array_equal(acts[0], acts[1])
    clean = E.CubeExpert(noise=0.0)
    clean.begin(np.random.default_rng(0))
    a = clean(start, goal, np.random.default_rng(0))
    np.testing.assert_allclose(a, np.clip(clean.clean_action(start, goal), -1, 1), atol=1e-6)


def test_collect_episode_retargets_like_ogbench() -> None:
    ep = E.collect_episode(np.random.default_rng(12), steps=150)
    assert ep.states.shape == (151, C.STATE_DIM) and ep.actions.shape == (150, 5)
    targets = {tuple(row) for row in ep.states[:, C.TARGET_POS]}
    assert ep.targets == len(targets) >= 2, "the oracle finishes a target well within 150 steps"
    assert ep.targets_reached >= 1
    z = ep.states[:, C.CUBE_POS][:, 2]
    assert np.all(z > 0.0) and np.all(z < 0.4)
