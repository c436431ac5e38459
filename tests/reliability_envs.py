"""Gymnasium ids of the toy envs for the reliability tests, for ``--env reliability_envs:<id>``."""

from __future__ import annotations

import gymnasium as gym

#: LineEnv whose φ is NaN at global env step 120.
NAN_LINE = "NaNLine-v0"
#: LineEnv without failures.
LINE = "ReliableLine-v0"

for _id, _kwargs in ((NAN_LINE, {"nan_phi_at": 120}), (LINE, {})):
    if _id not in gym.registry:
        gym.register(_id, entry_point="toy_envs:LineEnv", kwargs=_kwargs)

#: Corridor (discrete actions) without failures.
CORRIDOR = "ReliableCorridor-v0"
if CORRIDOR not in gym.registry:
    gym.register(CORRIDOR, entry_point="toy_envs:Corridor")
