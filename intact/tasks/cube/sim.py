"""Cube: OGBench's cube-single (a UR5e arm with a Robotiq 2F-85 gripper and one 4 cm cube).

The physics, the 5-D relative end-effector controller and the scene are OGBench's own
(`ogbench.manipspace.envs.cube_env.CubeEnv` in its data-collection mode, with the colours of
its pixel-based `visual-cube-single-v0`); this module wraps them so that a flat state vector
determines everything and frames are cheap on a CPU. The choices that matter downstream:

* A state is one flat float64 vector of STATE_DIM = 75 values, all float32-exact:
  qpos (21: six arm joints, eight gripper joints, the cube's free joint as xyz + wxyz),
  qvel (20), MuJoCo's qacc_warmstart (20), the actuator controls of the last action (7) and
  the target cube pose (mocap xyz + wxyz). The warm start is the solver's initial guess,
  kept so that a restore is exact by construction (in the runs checked a cold start gave the
  same states, as the Newton solver converges fully, but nothing guarantees it). The controls
  are rewritten before every physics step, but the contact forces of the forward pass depend
  on them, and the oracle reads the gripper's grasp from those forces (OGBench's
  `gripper_contact`), so they are part of what a row must restore. The target pose moves no
  body and draws nothing; it is what the oracle steers to and what OGBench's own success
  compares with.
* float32 states. After every step the state is rounded to float32 and MuJoCo's forward pass
  is recomputed from it. A dataset stores float32, so a stored row restores the simulator
  exactly, replaying the stored actions reproduces the following rows bit for bit, and a row
  re-renders to its stored frame byte for byte (same process and GL stack; across machines
  Mesa builds may differ by a few levels). The forward pass after each step also refreshes
  the site poses the controller reads: OGBench reads them as left by `mj_step`, one physics
  substep (2 ms) stale, which is hidden state that no restore can reproduce. The dynamics are
  otherwise OGBench's: 25 substeps of 2 ms per action, the same IK, gains and clipping.
* Goals are full states (a dataset row): `render_state(goal_state)` is the goal image, arm
  included. Success compares the cube poses of the state and the goal (`cube_pose`), which
  also accepts a bare 7-D pose so predicates can be checked on hand-built cases.
* One compiled model per process. Building OGBench's MJCF takes seconds, and the evaluator
  makes one env per episode; every `CubeEnv` therefore owns its MjData but shares the model,
  OGBench's controller code and one renderer per resolution (not thread-safe; Ray runs one
  job per process).
* Rendering for CPUs: the shared model's shadow map is switched off (shadowsize 0) and
  multisampling is disabled (offsamples 0) before any renderer exists, and frames are
  rendered directly at the target resolution from OGBench's `front_pixels` camera. On the
  2-core machine a frame took ~26 ms at 64x64 and ~31 ms at 224x224, against ~160 and ~105 ms
  with OGBench's defaults. The look changes: no cast shadows and a darker floor (mean
  absolute difference ~16/255 per channel at 224x224 against a default frame).

Protocols (`PROTOCOLS`, NOTES section 5): "official" and "moderate" share the per-step
predicate "cube centre within 4 cm of the goal's" (moderate's other change, dropping pairs that
are solved at the start, is the evaluator's); "strict" asks for <= 3 cm and an orientation
error <= 15 degrees modulo the 24 proper rotations of a cube, held for `HOLD_STEPS["strict"]`
consecutive steps (the evaluator counts the hold; `CubeEnv` counts it in `info["hold"]` and
terminates when it is reached).

Import torch before the first frame is rendered (the module does so itself when torch is
installed): loading torch after Mesa's GL libraries crashed Python on these machines.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

# --- State layout -----------------------------------------------------------------------------
NQ = 21
NV = 20
NU = 7
QPOS = slice(0, NQ)
QVEL = slice(NQ, NQ + NV)
WARMSTART = slice(NQ + NV, NQ + 2 * NV)
CTRL = slice(NQ + 2 * NV, NQ + 2 * NV + NU)
_T = NQ + 2 * NV + NU
TARGET_POS = slice(_T, _T + 3)
TARGET_QUAT = slice(_T + 3, _T + 7)
STATE_DIM = _T + 7  # 75
ARM_QPOS = slice(0, 6)
CUBE_QPOS_ADR = 14  # the cube's free joint: qpos[14:17] xyz, qpos[17:21] wxyz
CUBE_POS = slice(CUBE_QPOS_ADR, CUBE_QPOS_ADR + 3)
CUBE_QUAT = slice(CUBE_QPOS_ADR + 3, CUBE_QPOS_ADR + 7)
POSE_DIM = 7  # a bare cube pose: xyz + wxyz

# --- Task constants ---------------------------------------------------------------------------
ACTION_DIM = 5  # relative effector x, y, z, yaw and gripper opening, each in [-1, 1]
CUBE_HALF = 0.02  # m
SUCCESS_RADIUS = 0.04  # official / moderate: cube centre within 4 cm (OGBench's <=)
STRICT_RADIUS = 0.03
STRICT_ANGLE_DEG = 15.0
PROTOCOLS: tuple[str, ...] = ("official", "moderate", "strict")
# Consecutive successful steps each protocol asks for (the evaluator counts them) and whether
# it drops pairs that are solved before acting.
HOLD_STEPS: dict[str, int] = {"official": 1, "moderate": 1, "strict": 3}
HOLDS = HOLD_STEPS  # the name the other tasks use
DROPS_INITIALLY_SOLVED: dict[str, bool] = {"official": False, "moderate": True, "strict": True}
CAMERA = "front_pixels"
CONTROL_DT = 0.05  # s per action (25 physics steps of 2 ms)
QUAT_TOL = 1e-3  # |norm - 1| allowed for the quaternions of a state


# --- States -----------------------------------------------------------------------------------
def quantize(state: Any) -> np.ndarray:
    """Check a state's shape and values and round it to float32 (returned as float64 (75,))."""
    arr = np.asarray(state, dtype=np.float64).reshape(-1)
    if arr.shape != (STATE_DIM,):
        raise ValueError(f"a Cube state has {STATE_DIM} values; got shape {np.shape(state)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("a Cube state must be finite")
    out = arr.astype(np.float32).astype(np.float64)
    for name, sl in (("cube", CUBE_QUAT), ("target", TARGET_QUAT)):
        norm = float(np.linalg.norm(out[sl]))
        if abs(norm - 1.0) > QUAT_TOL:
            raise ValueError(f"the {name} quaternion of a Cube state has norm {norm:.6f}")
    return out


def make_state(
    qpos: Any,
    qvel: Any | None = None,
    target_pos: Any | None = None,
    target_quat: Any | None = None,
    warmstart: Any | None = None,
    ctrl: Any | None = None,
) -> np.ndarray:
    """Assemble a state from its parts, e.g. a row of a dataset that has qpos/qvel only.

    Missing parts default to zero velocity, a cold solver start, zero controls and a target
    equal to the cube's own pose. A cold start is what `mj_resetData` gives; such a row restores the
    pose and velocities exactly but its next steps may differ slightly from the run it
    was recorded in."""
    qpos = np.asarray(qpos, dtype=np.float64).reshape(NQ)
    s = np.zeros(STATE_DIM, dtype=np.float64)
    s[QPOS] = qpos
    if qvel is not None:
        s[QVEL] = np.asarray(qvel, dtype=np.float64).reshape(NV)
    if warmstart is not None:
        s[WARMSTART] = np.asarray(warmstart, dtype=np.float64).reshape(NV)
    if ctrl is not None:
        s[CTRL] = np.asarray(ctrl, dtype=np.float64).reshape(NU)
    s[TARGET_POS] = qpos[CUBE_POS] if target_pos is None else np.asarray(target_pos).reshape(3)
    s[TARGET_QUAT] = qpos[CUBE_QUAT] if target_quat is None else np.asarray(target_quat).reshape(4)
    return quantize(s)


def cube_pose(x: Any) -> np.ndarray:
    """The cube pose (xyz, wxyz) of a full state, or a bare 7-D pose returned as is."""
    arr = np.asarray(x, dtype=np.float64).reshape(-1)
    if arr.shape == (POSE_DIM,):
        return arr.copy()
    if arr.shape == (STATE_DIM,):
        return arr[CUBE_QPOS_ADR : CUBE_QPOS_ADR + POSE_DIM].copy()
    raise ValueError(
        f"expected a Cube state ({STATE_DIM} values) or a pose ({POSE_DIM}); got {np.shape(x)}"
    )


# --- Rotations --------------------------------------------------------------------------------
def quat_mul(a: Any, b: Any) -> np.ndarray:
    """Hamilton product of wxyz quaternions (broadcasts over leading axes)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: Any) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def axis_angle_quat(axis: Any, angle_rad: float) -> np.ndarray:
    """The wxyz quaternion of a rotation by `angle_rad` about `axis` (any length > 0)."""
    v = np.asarray(axis, dtype=np.float64).reshape(3)
    v = v / np.linalg.norm(v)
    half = 0.5 * float(angle_rad)
    return np.concatenate([[math.cos(half)], math.sin(half) * v])


def rotation_angle(q: Any) -> np.ndarray:
    """Angle (rad, in [0, pi]) of the rotation of each wxyz quaternion (sign-invariant)."""
    q = np.asarray(q, dtype=np.float64)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def _cube_rotations() -> np.ndarray:
    """The 24 proper rotations that map a cube onto itself, as wxyz quaternions (24, 4).

    Identity; 90, 180, 270 degrees about the 3 face axes (9); 120 and 240 degrees about the
    4 body diagonals (8); 180 degrees about the 6 edge axes (6)."""
    quats = [np.array([1.0, 0.0, 0.0, 0.0])]
    for axis in np.eye(3):
        quats += [axis_angle_quat(axis, k * math.pi / 2.0) for k in (1, 2, 3)]
    for sy, sz in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        quats += [axis_angle_quat([1.0, sy, sz], k * 2.0 * math.pi / 3.0) for k in (1, 2)]
    for axis in ([1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]):
        quats.append(axis_angle_quat(axis, math.pi))
    out = np.stack(quats)
    out.setflags(write=False)
    return out


CUBE_ROTATIONS = _cube_rotations()


def orientation_error(quat: Any, goal_quat: Any) -> float:
    """Orientation error (degrees) between two cube poses, modulo the cube's 24 rotations.

    The relative rotation conj(goal) * quat is composed with every symmetry of the cube (in
    the cube's own frame) and the smallest rotation angle is returned; a cube turned by a
    quarter turn about a face axis therefore has zero error."""
    q = np.asarray(quat, dtype=np.float64).reshape(4)
    g = np.asarray(goal_quat, dtype=np.float64).reshape(4)
    rel = quat_mul(quat_conj(g / np.linalg.norm(g)), q / np.linalg.norm(q))
    return float(np.degrees(rotation_angle(quat_mul(rel, CUBE_ROTATIONS)).min()))


# --- Success ----------------------------------------------------------------------------------
def distance(state: Any, goal_state: Any, protocol: str = "official") -> float:
    """Distance (m) between the cube centres of a state and a goal (states or 7-D poses),
    the same under every protocol."""
    return float(np.linalg.norm(cube_pose(state)[:3] - cube_pose(goal_state)[:3]))


def _official(state: Any, goal_state: Any) -> bool:
    return distance(state, goal_state) <= SUCCESS_RADIUS


def _strict(state: Any, goal_state: Any) -> bool:
    if distance(state, goal_state) > STRICT_RADIUS:
        return False
    err = orientation_error(cube_pose(state)[3:], cube_pose(goal_state)[3:])
    return err <= STRICT_ANGLE_DEG


# Per-step predicates by protocol; holds are counted by the env and the evaluator.
PREDICATES: dict[str, Callable[[Any, Any], bool]] = {
    "official": _official,
    "moderate": _official,
    "strict": _strict,
}


def success(state: Any, goal_state: Any, protocol: str = "official") -> bool:
    """Whether `state` solves `goal_state` at this step under `protocol` (see module doc)."""
    try:
        predicate = PREDICATES[protocol]
    except KeyError:
        raise ValueError(
            f"unknown Cube protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}"
        ) from None
    return bool(predicate(state, goal_state))


# --- The shared simulator ---------------------------------------------------------------------
def _import_torch_first() -> None:
    """Load torch (when installed) before Mesa's GL libraries; the reverse order crashed."""
    with suppress(ImportError):  # torch is a project dependency; tolerate its absence
        importlib.import_module("torch")


class _Engine:
    """OGBench's cube-single compiled once per process, its controller and the renderers."""

    def __init__(self) -> None:
        from ogbench.manipspace.envs.cube_env import CubeEnv as OGBenchCubeEnv

        ogb = OGBenchCubeEnv(
            env_type="single",
            ob_type="pixels",  # the pixel scene: purple gripper pads, translucent arm
            mode="data_collection",  # free start and target sampling, success = target cube
            visualize_info=False,  # no target ghost, no success colours
            terminate_at_goal=False,
            width=64,
            height=64,
        )
        # Build the pixel-style scene, then make OGBench compute state observations only so
        # that none of its calls renders a frame with its own (slow) renderer.
        ogb._mjcf_model = ogb.build_mjcf_model()
        ogb._ob_type = "states"
        ogb.reset(seed=0)
        self.ogb = ogb
        self.model: mujoco.MjModel = ogb._model
        m = self.model
        if (m.nq, m.nv, m.nu, m.nmocap) != (NQ, NV, NU, 1) or m.na != 0:
            raise RuntimeError(f"unexpected OGBench cube model: nq={m.nq} nv={m.nv}")
        if int(m.joint("object_joint_0").qposadr[0]) != CUBE_QPOS_ADR:
            raise RuntimeError("unexpected qpos address of the cube's free joint")
        # CPU rendering: no shadow map, no multisampling (read when a renderer is created).
        m.vis.quality.shadowsize = 0
        m.vis.quality.offsamples = 0
        for gid in ogb._cube_target_geom_ids_list[0]:
            m.geom_rgba[gid, 3] = 0.0  # the target ghost stays invisible
        self.home = ogb._data
        self.scratch = mujoco.MjData(m)
        self.camera = m.camera(CAMERA).id
        self._renderers: dict[int, mujoco.Renderer] = {}

    @contextmanager
    def bind(self, data: mujoco.MjData, np_random: Any | None = None) -> Iterator[Any]:
        """Run OGBench's methods on `data` (and draw from `np_random`) for a moment."""
        ogb = self.ogb
        saved_rng = ogb._np_random
        ogb._data = data
        if np_random is not None:
            ogb._np_random = np_random
        try:
            yield ogb
        finally:
            ogb._data = self.home
            ogb._np_random = saved_rng

    def renderer(self, resolution: int) -> mujoco.Renderer:
        r = self._renderers.get(resolution)
        if r is None:
            _import_torch_first()
            g = self.model.vis.global_
            g.offwidth = max(int(g.offwidth), resolution)
            g.offheight = max(int(g.offheight), resolution)
            r = mujoco.Renderer(self.model, height=resolution, width=resolution)
            self._renderers[resolution] = r
        return r

    def render(self, data: mujoco.MjData, resolution: int) -> np.ndarray:
        r = self.renderer(resolution)
        r.update_scene(data, camera=self.camera, scene_option=self.ogb._scene_option)
        return r.render().copy()


_ENGINE: _Engine | None = None


def engine() -> _Engine:
    """The process-wide simulator (built on first use, a few seconds)."""
    global _ENGINE
    if _ENGINE is None:
        _ENGINE = _Engine()
    return _ENGINE


def read_state(data: mujoco.MjData) -> np.ndarray:
    """The state held by an MjData (not rounded)."""
    s = np.empty(STATE_DIM, dtype=np.float64)
    s[QPOS] = data.qpos
    s[QVEL] = data.qvel
    s[WARMSTART] = data.qacc_warmstart
    s[CTRL] = data.ctrl
    s[TARGET_POS] = data.mocap_pos[0]
    s[TARGET_QUAT] = data.mocap_quat[0]
    return s


def write_state(data: mujoco.MjData, state: np.ndarray) -> None:
    """Load a (checked) state into an MjData and recompute the forward pass from it."""
    eng = engine()
    data.qpos[:] = state[QPOS]
    data.qvel[:] = state[QVEL]
    data.qacc_warmstart[:] = state[WARMSTART]
    data.ctrl[:] = state[CTRL]
    data.mocap_pos[0] = state[TARGET_POS]
    data.mocap_quat[0] = state[TARGET_QUAT]
    mujoco.mj_forward(eng.model, data)


def physics_step(data: mujoco.MjData, action: Any) -> np.ndarray:
    """One action on `data`: OGBench's controller, 25 substeps, float32 rounding, forward.

    The action is cast to float32 (the dataset's dtype) and clipped to [-1, 1]. Returns the
    new state."""
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"a Cube action is {ACTION_DIM}-D; got shape {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"Cube action must be finite, got {a.tolist()}")
    a = np.clip(a, -1.0, 1.0).astype(np.float64)
    eng = engine()
    with eng.bind(data) as ogb:
        ogb.set_control(a)
    mujoco.mj_step(eng.model, data, nstep=eng.ogb._n_steps)
    state = quantize(read_state(data))
    write_state(data, state)
    return state


def render_state(state: Any, resolution: int = 64) -> np.ndarray:
    """Render any state to a uint8 (R, R, 3) frame (goal images are rendered this way)."""
    s = quantize(state)
    eng = engine()
    write_state(eng.scratch, s)
    return eng.render(eng.scratch, int(resolution))


def pair_ok(start: Any, goal: Any, protocol: str) -> bool:
    """Whether a (start, goal) pair may be drawn for `protocol`: any pair for "official"
    (initially solved ones included, the known defect); the CLEAR protocols drop pairs that
    are solved at the start."""
    if not DROPS_INITIALLY_SOLVED[protocol]:
        return True
    return not success(start, goal, protocol)


def render_states(states: Any, resolution: int = 64) -> np.ndarray:
    """Render a batch of states (N, 75) to uint8 frames (N, R, R, 3)."""
    arr = np.asarray(states, dtype=np.float64).reshape(-1, STATE_DIM)
    out = np.empty((arr.shape[0], resolution, resolution, 3), dtype=np.uint8)
    for i, s in enumerate(arr):
        out[i] = render_state(s, resolution)
    return out


def sample_pair(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal state drawn as OGBench's data collection draws them.

    Start: effector uniform in the arm sampling box with a random yaw (solved by IK), gripper
    open, cube uniform in the object box (on the table, random yaw), target uniform in the
    target box (on the table, random yaw), at rest. Goal: the cube at rest on its target pose
    and the arm at a fresh random pose (as OGBench renders its task goals)."""
    eng = engine()
    d = eng.scratch
    mujoco.mj_resetData(eng.model, d)
    with eng.bind(d, rng) as ogb:
        ogb.initialize_episode()
        mujoco.mj_forward(eng.model, d)
        start = quantize(read_state(d))
        ogb.initialize_arm()
        d.qpos[CUBE_POS] = d.mocap_pos[0]
        d.qpos[CUBE_QUAT] = d.mocap_quat[0]
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(eng.model, d)
        goal = quantize(read_state(d))
    return start, goal


def oracle_info(state: Any, goal_state: Any) -> dict[str, Any]:
    """OGBench's observation info (the keys its oracles read) for a state and a goal."""
    s = quantize(state).copy()
    pose = cube_pose(goal_state)
    s[TARGET_POS] = pose[:3]
    s[TARGET_QUAT] = pose[3:]
    eng = engine()
    d = eng.scratch
    write_state(d, s)
    mujoco.mj_rnePostConstraint(eng.model, d)  # contact forces for the gripper contact signal
    with eng.bind(d) as ogb:
        ogb._target_block = 0
        return ogb.compute_ob_info()
