"""Gymnasium conventions shared by the four tasks (issue 14), through `TaskEnv`.

Registration by `import intact` alone, render_mode None, episode lengths through
`gymnasium.make`, `check_env` without a single warning, one hold counter with termination at
HOLDS[protocol] consecutive successes (Cube's strict protocol included), and exact restores
from reset options."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402, F401  (before any MuJoCo GL context; the reverse order crashed)
from gymnasium.utils.env_checker import check_env  # noqa: E402

from intact.tasks import EVAL_BUDGET, REGISTRY, TASKS  # noqa: E402

RES = 16  # every renderer accepts it and it keeps MuJoCo frames cheap
NAMES = sorted(REGISTRY)
CASES = [(name, p) for name in NAMES for p in ("official", "moderate", "strict")]


def _env_id(name: str) -> str:
    return REGISTRY[name].env_id


def _messages(caught: list[warnings.WarningMessage]) -> list[str]:
    return [f"{w.category.__name__}: {w.message}" for w in caught]


@pytest.fixture(scope="module", autouse=True)
def _imported() -> None:
    """Import every task (and build Cube's engine) before warnings are recorded, so that
    what a test records is the env's own behaviour, not a dependency's import noise."""
    for name in NAMES:
        TASKS[name](resolution=RES)


def test_import_intact_alone_registers_every_task_without_loading_simulators() -> None:
    code = (
        "import sys, gymnasium, intact\n"
        f"ids = {[REGISTRY[n].env_id for n in NAMES]!r}\n"
        "assert all(i in gymnasium.registry for i in ids), ids\n"
        "heavy = ('torch', 'mujoco', 'pymunk', 'h5py', 'intact.tasks.tworoom')\n"
        "assert not [m for m in heavy if m in sys.modules], sys.modules.keys()\n"
        "env = gymnasium.make('intact/TwoRoom-v0', resolution=16)\n"
        "obs, info = env.reset(seed=0)\n"
        "assert obs['pixels'].shape == (16, 16, 3) and info['hold'] in (0, 1)\n"
        "assert 'mujoco' not in sys.modules and 'pymunk' not in sys.modules\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("name", NAMES)
def test_check_env_and_made_env_raise_no_warning(name: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        made = gymnasium.make(_env_id(name), resolution=RES)
        check_env(made.unwrapped)
        made.reset(seed=0)
        made.step(made.action_space.sample())
        assert made.render().shape == (RES, RES, 3)
        made.close()
    assert _messages(caught) == []


@pytest.mark.parametrize("name", NAMES)
def test_render_mode_none_keeps_pixels_in_observations(name: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(_env_id(name), resolution=RES, render_mode=None)
        obs, _ = env.reset(seed=0)
        assert env.render() is None
        obs2 = env.step(env.action_space.sample())[0]
    assert _messages(caught) == []
    for o in (obs, obs2):
        assert o["pixels"].shape == (RES, RES, 3) and o["pixels"].dtype == np.uint8
    with pytest.raises(ValueError, match="render_mode"):
        TASKS[name](resolution=RES, render_mode="human")


@pytest.mark.parametrize("name", NAMES)
def test_episode_lengths_through_make_and_the_env_argument(name: str) -> None:
    assert gymnasium.spec(_env_id(name)).max_episode_steps == EVAL_BUDGET
    env = gymnasium.make(_env_id(name), resolution=RES, max_episode_steps=3)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    truncated = [env.step(zero)[3] for _ in range(3)]
    assert truncated == [False, False, True]
    own = TASKS[name](resolution=RES, max_episode_steps=2)
    own.reset(seed=0)
    assert [own.step(zero)[3] for _ in range(2)] == [False, True]


@pytest.mark.parametrize(("name", "protocol"), CASES, ids=[f"{n}-{p}" for n, p in CASES])
def test_one_hold_counter_terminates_at_the_protocols_hold(name: str, protocol: str) -> None:
    """A goal equal to the start is solved on the reset row and, with still actions, on every
    row after it: the hold counts those rows (the reset row included, as the evaluator does)
    and the episode terminates once it reaches HOLDS[protocol]. Cube used to terminate at
    the first success although its strict protocol holds for three rows."""
    env = TASKS[name](resolution=RES, protocol=protocol)
    need = env.HOLDS[protocol]
    _, info = env.reset(seed=0)
    assert info["hold"] == int(info["success"])
    start, far_goal = info["state"], info["goal_state"]
    assert not env.success(start, far_goal)

    _, info = env.reset(options={"state": start, "goal_state": start})
    assert info["success"] and info["hold"] == 1
    zero = np.zeros(env.action_space.shape, np.float32)
    for k in range(1, need + 2):
        _, reward, terminated, _, info = env.step(zero)
        assert info["success"] and info["hold"] == k + 1, (k, info["distance"])
        assert terminated == (k + 1 >= need), (k, need)
        assert reward == -info["distance"]

    env.set_goal_state(far_goal)  # a new goal restarts the count, and failing rows keep it 0
    _, _, terminated, _, info = env.step(zero)
    assert not info["success"] and info["hold"] == 0 and not terminated


def test_cube_strict_needs_three_consecutive_successes() -> None:
    env = TASKS["cube"](resolution=RES, protocol="strict")
    _, info = env.reset(seed=1)
    env.reset(options={"state": info["state"], "goal_state": info["state"]})
    zero = np.zeros(env.action_space.shape, np.float32)
    out = [env.step(zero) for _ in range(3)]
    assert [o[4]["hold"] for o in out] == [2, 3, 4]
    assert [o[2] for o in out] == [False, True, True]


@pytest.mark.parametrize("name", NAMES)
def test_reset_options_restore_a_state_exactly(name: str) -> None:
    rng = np.random.default_rng(7)
    live = TASKS[name](resolution=RES)
    live.reset(seed=3)
    for _ in range(4):
        live.step(rng.uniform(-1.0, 1.0, live.action_space.shape).astype(np.float32))
    state, goal = live.get_state(), live.get_goal_state()
    actions = rng.uniform(-1.0, 1.0, (3, *live.action_space.shape)).astype(np.float32)

    restored = TASKS[name](resolution=RES)
    obs, info = restored.reset(options={"state": state.astype(np.float32), "goal_state": goal})
    assert np.array_equal(restored.get_state(), state)
    assert np.array_equal(info["state"], state) and np.array_equal(info["goal_state"], goal)
    assert np.array_equal(obs["pixels"], live.render())
    for a in actions:
        o_live, r_live, *_ = live.step(a)
        o_rest, r_rest, *_ = restored.step(a)
        assert r_live == r_rest
        for key in o_live:
            assert np.array_equal(o_live[key], o_rest[key]), key
    with pytest.raises(ValueError):
        restored.reset(options={"state": np.zeros(3)})
