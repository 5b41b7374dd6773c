"""Reacher: dm_control's two-link planar arm driven to a goal *configuration* (NOTES sec. 5).

The physics is dm_control's suite reacher, compiled from the suite's own XML and assets
(links of 0.12 m, shoulder unbounded, wrist limited to +/-160 degrees, motors with gear 0.05,
timestep 0.02 s, contacts disabled). One environment step holds a 2-D torque in [-1, 1]^2 for
ACTION_REPEAT = 2 physics steps (0.04 s). The goal is a joint configuration, given to a
planner as an *image of the arm* in that configuration (`render_state(goal_state)`); the
suite's target sphere is hidden, so no frame shows where the goal is. What carries the rest of
the project:

* State = [shoulder, wrist, shoulder velocity, wrist velocity] (qpos, qvel). Nothing else in
  MuJoCo's data changes a step: the motors have no activation state, the time is not used,
  and the solver's warm start, the only other memory of the previous step (it only matters
  while the wrist presses on its limit), is disabled. A step is thus a pure function of
  (state, action).
* float32 states. After every environment step the state is rounded to the nearest float32
  value (and kept in float64), as in TwoRoom: a dataset stores float32, so a stored row is
  an exact simulator state, replaying the stored actions reproduces the following rows bit for
  bit and a row re-renders to its stored frame. The rounding (~1e-7 relative) is far below
  anything the dynamics or the predicates resolve.
* Rendering tuned for CPUs. Frames are rendered directly at the target resolution from the
  suite's fixed overhead camera, with no shadow map, no floor reflection and no multisampling
  (measured under Mesa's llvmpipe: about 14 -> 0.6 ms per 64 px frame and 26 -> 1.1 ms per
  224 px frame). One renderer per resolution is shared by every environment of a process,
  so evaluating 100 episodes at once opens one GL context, not 100. The renderer reads the
  joint angles only; the frame is a deterministic function of them.

Protocols (per-step predicates; the evaluator applies first hit or holds, HOLDS):

* "official": every joint within 0.05 rad of the goal, *all* angles compared periodically
  (the historical rule, which wraps even the bounded wrist);
* "moderate" (CLEAR): the unbounded shoulder compared periodically, the bounded wrist as a
  plain difference;
* "strict" (CLEAR): fingertip within 1 cm of the goal's fingertip, held for 2 steps.

Official and moderate can only disagree when |wrist - goal wrist| > 2 pi - 0.05, i.e. with
both wrists beyond ~3.12 rad; the joint limit (soft in MuJoCo, overshoot measured < 0.18 rad
under held full torques) keeps every reachable wrist inside +/-2.97 rad, so on reachable
states the two per-step predicates agree and they differ only in `distance` (e.g. wrists at
+2.7 and -2.7 rad are 0.88 rad apart officially and 5.4 rad apart under moderate).

Import note: MUJOCO_GL defaults to "egl" here, which only takes effect if MuJoCo was not
imported before this module; torch is imported before the first GL context is created
(importing torch after Mesa's GL libraries crashed Python on these machines, NOTES sec. 7).
"""

from __future__ import annotations

import math
import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control.suite import reacher as dmc_reacher  # noqa: E402

# --- Task constants -------------------------------------------------------------------------
ACTION_REPEAT = 2
LINK_LENGTHS = (0.12, 0.12)  # shoulder -> wrist, wrist -> fingertip (m)
JOINT_TOL = 0.05  # rad, official and moderate
FINGERTIP_TOL = 0.01  # m, strict
SHOULDER, WRIST = 0, 1
STATE_DIM = 4  # qpos (2) + qvel (2)
CAMERA = "fixed"

PROTOCOLS: tuple[str, ...] = ("official", "moderate", "strict")
# Consecutive successful steps a protocol asks for (the evaluator counts them).
HOLDS: dict[str, int] = {"official": 1, "moderate": 1, "strict": 2}
# How many radians past its +/-160 degree limit a restored wrist may be. MuJoCo's limit is a
# soft constraint: uniform random torques push the wrist up to ~0.14 rad beyond it, held
# full torques up to ~0.18 rad. Kept below pi - 2.79 - 0.025 = 0.32, where "official" and
# "moderate" could start to disagree (see the module docstring).
WRIST_SLACK = 0.25

_TWO_PI = 2.0 * math.pi


# --- Model ----------------------------------------------------------------------------------
def _build_model() -> mujoco.MjModel:
    """The suite reacher with the target hidden, warm start off and the cheap render settings."""
    xml, assets = dmc_reacher.get_model_and_assets()
    model = mujoco.MjModel.from_xml_string(xml, assets)
    # Warm start is the solver's only memory of the previous step; without it a step is a
    # pure function of (qpos, qvel, ctrl), so a restored row steps exactly like the live one.
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_WARMSTART)
    # The target sphere goes to geom group 3, which the default visual options do not draw.
    target = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "target")
    model.geom_group[target] = 3
    model.geom_rgba[target, 3] = 0.0
    model.light_castshadow[:] = 0  # no shadow map pass
    model.mat_reflectance[:] = 0.0  # no mirrored floor pass
    model.vis.quality.offsamples = 0  # no multisampling
    return model


MODEL = _build_model()
TIMESTEP = float(MODEL.opt.timestep)  # 0.02 s per physics step
STEP_SECONDS = TIMESTEP * ACTION_REPEAT  # 0.04 s per environment step
_WRIST_JOINT = mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_JOINT, "wrist")
WRIST_LIMIT = float(MODEL.jnt_range[_WRIST_JOINT, 1])  # 160 degrees in radians
_CAMERA_ID = mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)


def quantize(state: Any) -> np.ndarray:
    """A state [qpos, qvel] rounded to float32 precision, as float64 of shape (4,).

    A 2-vector is read as qpos at rest (zero velocities)."""
    arr = np.asarray(state, dtype=np.float64).reshape(-1)
    if arr.shape == (2,):
        arr = np.concatenate([arr, np.zeros(2)])
    if arr.shape != (STATE_DIM,):
        raise ValueError(
            f"a Reacher state is [shoulder, wrist, d_shoulder, d_wrist]; got {np.shape(state)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"a Reacher state must be finite, got {arr.tolist()}")
    return arr.astype(np.float32).astype(np.float64)


def is_valid(state: Any, slack: float = WRIST_SLACK) -> bool:
    """Whether the wrist angle is within its range (plus `slack` rad of soft-limit overshoot)."""
    return abs(float(quantize(state)[WRIST])) <= WRIST_LIMIT + slack


def sample_configuration(rng: np.random.Generator) -> np.ndarray:
    """A state at rest with the shoulder uniform in [-pi, pi) and the wrist uniform in range.

    This is the suite's episode initialisation (randomize_limited_and_rotational_joints)."""
    q = [rng.uniform(-math.pi, math.pi), rng.uniform(-WRIST_LIMIT, WRIST_LIMIT)]
    return quantize(q)


# --- Dynamics -------------------------------------------------------------------------------
def _clean_action(action: Any) -> np.ndarray:
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"a Reacher action is 2-D; got shape {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"Reacher action must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def _advance(data: mujoco.MjData, state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Load `state` into `data`, hold `action` for ACTION_REPEAT physics steps, read it back."""
    data.qpos[:] = state[:2]
    data.qvel[:] = state[2:]
    data.ctrl[:] = action
    mujoco.mj_step(MODEL, data, nstep=ACTION_REPEAT)
    return quantize(np.concatenate([data.qpos, data.qvel]))


def advance(data: mujoco.MjData, state: np.ndarray, action: Any) -> np.ndarray:
    """One environment step of a canonical `state` on the caller's MjData (every env owns one,
    so envs never share scratch memory); `step_state` is the same on a module-wide one."""
    return _advance(data, state, _clean_action(action))


_STEP_DATA: mujoco.MjData | None = None


def step_state(state: Any, action: Any) -> np.ndarray:
    """One environment step of the dynamics as a pure function: the next float32-exact state.

    The action is cast to float32 (the dataset's dtype) and clipped to [-1, 1]; it is held for
    two physics steps. `ReacherEnv.step` runs exactly this (`advance`)."""
    global _STEP_DATA
    if _STEP_DATA is None:
        _STEP_DATA = mujoco.MjData(MODEL)
    return _advance(_STEP_DATA, quantize(state), _clean_action(action))


# --- Success --------------------------------------------------------------------------------
def _wrapped(d: np.ndarray) -> np.ndarray:
    """|d| measured around the circle, in [0, pi]."""
    return np.abs(np.remainder(d + math.pi, _TWO_PI) - math.pi)


def fingertip(state: Any) -> np.ndarray:
    """Fingertip (x, y) in metres from the joint angles (the suite's 'finger' body)."""
    q = np.asarray(state, dtype=np.float64).reshape(-1)
    a, b = float(q[SHOULDER]), float(q[SHOULDER] + q[WRIST])
    l1, l2 = LINK_LENGTHS
    return np.array([l1 * math.cos(a) + l2 * math.cos(b), l1 * math.sin(a) + l2 * math.sin(b)])


def joint_errors(state: Any, goal_state: Any, protocol: str = "official") -> np.ndarray:
    """Per-joint absolute angle errors (rad) as the joint protocols compare them.

    "official" wraps both joints; "moderate" wraps the shoulder only."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)[:2]
    g = np.asarray(goal_state, dtype=np.float64).reshape(-1)[:2]
    d = s - g
    if protocol == "official":
        return _wrapped(d)
    if protocol == "moderate":
        return np.array([_wrapped(d[SHOULDER]), abs(d[WRIST])])
    raise ValueError(f"protocol {protocol!r} does not compare joints; use 'official'/'moderate'")


def fingertip_distance(state: Any, goal_state: Any) -> float:
    """Euclidean distance (m) between the fingertips of two configurations."""
    d = fingertip(state) - fingertip(goal_state)
    return float(math.hypot(d[0], d[1]))


def distance(state: Any, goal_state: Any, protocol: str = "official") -> float:
    """The quantity the protocol thresholds: the largest joint error (rad) for "official" and
    "moderate", the fingertip distance (m) for "strict"."""
    if protocol == "strict":
        return fingertip_distance(state, goal_state)
    if protocol in ("official", "moderate"):
        return float(np.max(joint_errors(state, goal_state, protocol)))
    raise ValueError(f"unknown Reacher protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}")


def success(state: Any, goal_state: Any, protocol: str = "official") -> bool:
    """The per-step predicate of `protocol` (holds are counted by the caller, HOLDS).

    official: every joint within 0.05 rad, all angles wrapped; moderate: the same with only the
    shoulder wrapped; strict: fingertip within 1 cm. Only the angles matter (not velocities)."""
    tol = FINGERTIP_TOL if protocol == "strict" else JOINT_TOL
    return distance(state, goal_state, protocol) <= tol


def pair_ok(start: Any, goal: Any, protocol: str) -> bool:
    """Whether a (start, goal) pair may be drawn for `protocol`: any pair for "official"
    (initially solved pairs included, the known defect); for the CLEAR protocols only pairs
    that the protocol's predicate does not already solve at the start."""
    if protocol == "official":
        return True
    return not success(start, goal, protocol)


# --- Rendering ------------------------------------------------------------------------------
class _Renderer:
    """An offscreen renderer at one resolution with its own scratch data (not thread-safe)."""

    def __init__(self, resolution: int) -> None:
        import torch  # noqa: F401  (torch must be loaded before Mesa's GL libraries)

        self.resolution = resolution
        self.data = mujoco.MjData(MODEL)
        try:
            self.renderer = mujoco.Renderer(MODEL, resolution, resolution)
        except Exception as exc:  # mujoco.FatalError, GLFW or EGL errors
            raise RuntimeError(
                "could not open a MuJoCo offscreen GL context; on a headless machine set "
                "MUJOCO_GL=egl (or osmesa) before anything imports mujoco"
            ) from exc

    def render(self, qpos: np.ndarray) -> np.ndarray:
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(MODEL, self.data)
        self.renderer.update_scene(self.data, camera=_CAMERA_ID)
        return self.renderer.render()


_RENDERERS: dict[int, _Renderer] = {}


def renderer(resolution: int) -> _Renderer:
    """The process's renderer at `resolution`, opened on first use (one GL context each)."""
    r = _RENDERERS.get(resolution)
    if r is None:
        if not 8 <= resolution <= min(MODEL.vis.global_.offwidth, MODEL.vis.global_.offheight):
            raise ValueError(f"resolution must be in [8, 480], got {resolution}")
        r = _Renderer(resolution)
        _RENDERERS[resolution] = r
    return r


def close_renderers() -> None:
    """Free every shared GL context of this process (the next render opens a new one)."""
    for r in _RENDERERS.values():
        r.renderer.close()
    _RENDERERS.clear()


def render_states(states: Any, resolution: int) -> np.ndarray:
    """Render a batch of states (N, 4) (or qpos (N, 2)) to uint8 frames (N, R, R, 3).

    Only the (float32-rounded) joint angles are read, so a frame is a function of them."""
    arr = np.atleast_2d(np.asarray(states, dtype=np.float64))
    arr = arr.reshape(-1, arr.shape[-1])
    r = renderer(int(resolution))
    out = np.empty((arr.shape[0], r.resolution, r.resolution, 3), dtype=np.uint8)
    for i, s in enumerate(arr):
        out[i] = r.render(quantize(s)[:2])
    return out


def render_state(state: Any, resolution: int) -> np.ndarray:
    """Render one state to a uint8 (R, R, 3) frame (the goal image is rendered this way)."""
    return render_states(np.asarray(state, dtype=np.float64).reshape(1, -1), resolution)[0]
