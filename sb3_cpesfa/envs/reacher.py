"""Reacher with four fixed targets as a successor-feature task env (paper appendix A, Figure 6b)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from gymnasium.utils import EzPickle

from sb3_cpesfa.envs.core import NINE_ACTIONS, SFTaskMixin
from sb3_cpesfa.tasks import task_table, validate_task

#: The four fixed targets (x, y) in metres, relative to the arm's base.
TARGETS = np.array([[0.0, 0.14], [0.14, 0.0], [-0.14, 0.0], [0.0, -0.14]])
#: Episode length (the registered time limit).
REACHER_HORIZON = 50
#: Length of the first link and distance from the elbow to the fingertip (Gymnasium's reacher.xml).
LINK_LENGTHS = (0.1, 0.11)
#: Elbow joint range in radians (Gymnasium's reacher.xml); a soft limit, so the upper bound ignores it.
ELBOW_RANGE = 3.0
#: Scale applied to the joint velocities in the observation (as MO-Gymnasium's mo-reacher does).
VELOCITY_SCALE = 0.1
#: The 9 discrete actions {-1, 0, 1}^2 of the discrete variant, index -> (torque0, torque1).
DISCRETE_TORQUES = NINE_ACTIONS
#: Start configuration (shoulder, elbow) in radians; uniform noise of +-0.1 rad is added at reset.
START_QPOS = np.array([0.0, np.pi / 2])


def reacher_features(fingertip_xy: np.ndarray) -> np.ndarray:
    """
    The Reacher features: ``phi_i = 1 - 4 * ||fingertip - target_i||``.

    :param fingertip_xy: Fingertip position(s), shape (2,) or (n, 2).
    :return: Features, shape (4,) or (n, 4).
    """
    tip = np.asarray(fingertip_xy, dtype=np.float64)
    return 1.0 - 4.0 * np.linalg.norm(tip[..., None, :] - TARGETS, axis=-1)


def _reachable_points(n_radii: int, n_angles: int, r_low: float, r_high: float) -> np.ndarray:
    radii = np.linspace(r_low, r_high, n_radii)
    angles = np.linspace(-np.pi, np.pi, n_angles, endpoint=False)
    rr, aa = np.meshgrid(radii, angles, indexing="ij")
    return np.stack([rr * np.cos(aa), rr * np.sin(aa)], axis=-1).reshape(-1, 2)


def reacher_step_bound(w: object) -> float:
    """
    Best per-step reward ``max_p phi(p) @ w`` over the fingertip's reachable annulus.

    The maximum is found numerically: a polar grid over the annulus, the targets themselves (where
    they are reachable), then two rounds of refinement around the best grid point. The result is
    within about 1e-6 of the true maximum.

    :param w: Task weights, shape (4,).
    :return: The per-step maximum of the reward.
    :raises ValueError: for weights of another shape, non-numbers or non-finite values.
    """
    w = validate_task(w, len(TARGETS))
    r_high = LINK_LENGTHS[0] + LINK_LENGTHS[1]
    # The elbow limit is soft in MuJoCo (the arm passes it under torque), so take every elbow angle:
    # the fingertip's distance from the base is then anywhere in [|l1 - l2|, l1 + l2].
    r_low = abs(LINK_LENGTHS[0] - LINK_LENGTHS[1])
    candidates = np.concatenate([_reachable_points(220, 1440, r_low, r_high), TARGETS])
    best = candidates[np.argmax(reacher_features(candidates) @ w)]
    span = np.array([r_high - r_low, 2 * np.pi])
    for _ in range(3):
        span = span / 100.0
        r0, a0 = float(np.hypot(*best)), float(np.arctan2(best[1], best[0]))
        radii = np.clip(np.linspace(r0 - span[0], r0 + span[0], 201), r_low, r_high)
        angles = np.linspace(a0 - span[1], a0 + span[1], 201)
        rr, aa = np.meshgrid(radii, angles, indexing="ij")
        local = np.stack([rr * np.cos(aa), rr * np.sin(aa)], axis=-1).reshape(-1, 2)
        local = np.concatenate([local, best[None]])
        best = local[np.argmax(reacher_features(local) @ w)]
    return float(reacher_features(best) @ w)


def reacher_upper_bound(w: object, horizon: int = REACHER_HORIZON) -> float:
    """
    Upper bound on the return of one Reacher episode under task ``w``: ``horizon`` times the per-step
    optimum of ``phi @ w`` over the reachable disc (docs/tasks.md). It ignores the time needed to reach the
    best point, so it is a bound, not always attainable; for task 1 it is exactly ``1.0 * horizon``.

    :param w: Task weights, shape (4,).
    :param horizon: Steps per episode.
    :return: The bound on the undiscounted return.
    """
    return horizon * reacher_step_bound(w)


class SFReacherEnv(ReacherEnv, SFTaskMixin):
    """
    ## Description
    The two-link arm of Gymnasium's MuJoCo Reacher (its ``reacher.xml`` and physics, frame skip 2)
    with the moving target replaced by four fixed targets at (0, 0.14), (0.14, 0), (-0.14, 0) and
    (0, -0.14) (paper appendix A; Barreto et al. 2017).

    ## Action Space
    ``Box(-1, 1, (2,))``: the torques of the shoulder and the elbow.

    ## Observation Space
    ``Box(-inf, inf, (6,))``: cos and sin of both joint angles, then both joint velocities times
    0.1 (as MO-Gymnasium's ``mo-reacher``). The paper says 5 values; it does not say which, so we keep
    the six that describe the arm's state fully.

    ## Features and Rewards
    ``phi_i = 1 - 4 * ||fingertip_xy - target_i||``, measured after the step, ``info["phi"]``; the
    reward is ``phi @ w`` with no control cost. The fingertip position is ``info["fingertip"]``.

    ## Starting State
    Shoulder 0, elbow pi/2 (as MO-Gymnasium's ``mo-reacher``), plus uniform noise of +-0.1 rad on both
    angles and +-0.005 on both velocities, drawn from ``self.np_random``.

    ## Episode End
    Never terminates; truncated after 50 steps by the registered time limit.

    ## Rendering
    ``render_mode="rgb_array"`` draws the four targets coloured by their weight: green for positive,
    red for negative, grey for zero, brighter for a larger magnitude.

    :param task: Initial task weights (default: task 1 of the Reacher table).
    :param kwargs: Passed to Gymnasium's ``ReacherEnv`` (``render_mode``, ``width``, ``height``, ...).
    """

    phi_dim = 4

    def __init__(self, task: object | None = None, **kwargs: Any) -> None:
        self._target_geom_ids: list[int] = []
        ReacherEnv.__init__(self, reward_control_weight=0.0, **kwargs)
        EzPickle.__init__(self, task=task, **kwargs)
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(6,), dtype=np.float32)
        self._init_task(task, task_table("reacher")[0])

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        # Gymnasium's reacher.xml, with its movable target body replaced by four fixed target spheres.
        spec = mujoco.MjSpec.from_file(self.fullpath)
        spec.delete(spec.body("target"))
        for i, (x, y) in enumerate(TARGETS):
            spec.worldbody.add_geom(
                name=f"target{i + 1}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[0.012, 0.0, 0.0],
                pos=[x, y, 0.01],
                contype=0,
                conaffinity=0,
            )
        model = spec.compile()
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._target_geom_ids = [model.geom(f"target{i + 1}").id for i in range(len(TARGETS))]
        return model, mujoco.MjData(model)

    def _on_task_changed(self) -> None:
        scale = max(float(np.abs(self._task).max()), 1e-12)
        for geom_id, weight in zip(self._target_geom_ids, self._task, strict=True):
            level = 0.35 + 0.65 * abs(weight) / scale
            rgba = (
                [0.0, level, 0.0, 1.0]
                if weight > 0
                else [level, 0.0, 0.0, 1.0]
                if weight < 0
                else [0.5] * 3 + [1.0]
            )
            self.model.geom_rgba[geom_id] = rgba

    def fingertip(self) -> np.ndarray:
        """The fingertip's (x, y) position now."""
        return self.get_body_com("fingertip")[:2].copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """
        Apply the torques for one step (the frame skip's simulation steps).

        :param action: The two joint torques, each in [-1, 1].
        :return: Observation, reward ``φᵀw``, terminated (never), truncated (by the time limit wrapper
            only) and an info dict with ``"phi"`` (φ) and ``"fingertip"`` (its x, y).
        """
        self.do_simulation(action, self.frame_skip)
        # mj_step computes positions before integrating, so refresh them for the state after the step.
        mujoco.mj_kinematics(self.model, self.data)
        tip = self.fingertip()
        phi = reacher_features(tip)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self.sf_reward(phi), False, False, {"phi": phi, "fingertip": tip}

    def reset_model(self) -> np.ndarray:
        qpos = START_QPOS + self.np_random.uniform(low=-0.1, high=0.1, size=self.model.nq)
        qvel = self.np_random.uniform(low=-0.005, high=0.005, size=self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()

    def _get_obs(self) -> np.ndarray:
        theta = self.data.qpos[:2]
        obs = np.concatenate([np.cos(theta), np.sin(theta), VELOCITY_SCALE * self.data.qvel[:2]])
        return obs.astype(np.float32)

    def upper_bound(self, w: object | None = None) -> float:
        """
        Upper bound on an episode's return, see :func:`reacher_upper_bound`.

        :param w: Task weights (default: the current task).
        :return: The bound.
        """
        return reacher_upper_bound(self._task if w is None else validate_task(w, self.phi_dim))


class SFReacherDiscreteEnv(SFReacherEnv):
    """
    :class:`SFReacherEnv` with the 9 discrete actions {-1, 0, 1}^2 (paper appendix A); action ``k``
    applies the torques :data:`DISCRETE_TORQUES` ``[k]``.

    :param task: Initial task weights (default: task 1 of the Reacher table).
    :param kwargs: Passed to :class:`SFReacherEnv`.
    """

    def __init__(self, task: object | None = None, **kwargs: Any) -> None:
        super().__init__(task=task, **kwargs)
        self.action_space = spaces.Discrete(len(DISCRETE_TORQUES))

    def step(self, action: np.integer | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """
        Apply the torques of discrete action ``action`` for one step.

        :param action: An index into :data:`DISCRETE_TORQUES`.
        :return: As :meth:`SFReacherEnv.step`.
        """
        return super().step(DISCRETE_TORQUES[int(action)])
