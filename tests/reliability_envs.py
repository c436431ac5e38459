"""Gymnasium ids of the toy envs for the reliability tests, for ``--env reliability_envs:<id>``."""

from __future__ import annotations

import gymnasium as gym

#: LineEnv whose φ is NaN at global env step 120.
NAN_LINE = "NaNLine-v0"
#: LineEnv whose φ has one entry too few from global env step 30 on.
SHORT_PHI_LINE = "ShortPhiLine-v0"
#: LineEnv without failures.
LINE = "ReliableLine-v0"
#: LineEnv whose steps 101-120 of each instance take 0.1 s: for a 600-step run with evaluations of
#: 2 episodes every 200 steps, the eval env's steps 101-120 are in the final evaluation.
SLOW_END_LINE = "SlowEndLine-v0"
#: LineEnv whose steps wait while the file named by the environment variable ``GATE_VARIABLE`` exists.
GATED_LINE = "GatedLine-v0"
GATE_VARIABLE = "CPESFA_TEST_GATE"
#: LineEnv whose reward is φᵀw + 1 from global env step 300 on.
DRIFTING_REWARD_LINE = "DriftingRewardLine-v0"
#: LineEnv under a wrapper that adds 1 to every reward (not φᵀw from the first step).
OFFSET_REWARD_LINE = "OffsetRewardLine-v0"

_LINES: tuple[tuple[str, dict[str, object]], ...] = (
    (NAN_LINE, {"nan_phi_at": 120}),
    (SHORT_PHI_LINE, {"short_phi_at": 30}),
    (LINE, {}),
    (SLOW_END_LINE, {"slow_steps": (101, 120, 0.1)}),
    (GATED_LINE, {"gate_variable": GATE_VARIABLE}),
    (DRIFTING_REWARD_LINE, {"reward_bonus_from": 300}),
)
for _id, _kwargs in _LINES:
    if _id not in gym.registry:
        gym.register(_id, entry_point="toy_envs:LineEnv", kwargs=_kwargs)


def offset_reward_line() -> gym.Env:
    """:return: A LineEnv whose rewards a ``TransformReward`` wrapper raises by 1."""
    from toy_envs import LineEnv

    return gym.wrappers.TransformReward(LineEnv(), lambda reward: reward + 1.0)


if OFFSET_REWARD_LINE not in gym.registry:
    gym.register(OFFSET_REWARD_LINE, entry_point=offset_reward_line)

#: Corridor (discrete actions) without failures.
CORRIDOR = "ReliableCorridor-v0"
if CORRIDOR not in gym.registry:
    gym.register(CORRIDOR, entry_point="toy_envs:Corridor")
