"""Save one small model of each public algorithm, and its actions on four fixed observations.

python tests/data/saved_models/make_saved_models.py tests/data/saved_models
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, "tests")
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import SFDQN, SFGPISAC, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, SACRelabel

SMALL = {"net_arch": {"pi": [8], "qf": [16]}, "repr_dim": 4, "encoder_arch": [8]}
CASES = {
    "cpesfa_sac": (CPeSFASAC, LineEnv, {"policy_kwargs": SMALL}),
    "sf_sac": (CPeSFASAC, LineEnv, {"policy_kwargs": {**SMALL, "repr_dim": 0}}),
    "sf_sac_gpi": (SFGPISAC, LineEnv, {"policy_kwargs": {"net_arch": {"pi": [8], "qf": [16]}}}),
    "cpesfa_discrete": (
        CPeSFADiscreteSAC, Corridor, {"policy_kwargs": {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}}
    ),
    "sfdqn": (SFDQN, Corridor, {"policy_kwargs": {"net_arch": [16]}}),
    "pesfa": (PeSFA, Corridor, {"policy_kwargs": {"net_arch": [16]}}),
    "sac_relabel": (SACRelabel, LineEnv, {"policy_kwargs": {"net_arch": [16]}}),
}  # fmt: skip


def main(out: Path) -> None:
    th.set_num_threads(1)
    expected = {}
    for name, (cls, env_class, kwargs) in CASES.items():
        env = env_class()
        model = cls("MlpPolicy", env, learning_starts=20, batch_size=8, seed=0, buffer_size=200, **kwargs)
        model.learn(40)
        if hasattr(model, "snapshot_policy"):
            model.snapshot_policy()
        model.set_task(np.array(model.task)[::-1].copy())  # a second task (a second head for SF-DQN)
        model.learn(30, reset_num_timesteps=False)
        model.save(out / f"{name}.zip")
        rng = np.random.default_rng(0)
        low = np.maximum(env.observation_space.low, -1)
        high = np.minimum(env.observation_space.high, 1)
        obs = rng.uniform(low, high, size=(4, *env.observation_space.shape)).astype(np.float32)
        actions, _ = model.predict(obs, deterministic=True)
        expected[name] = {
            "observations": obs.tolist(),
            "actions": np.asarray(actions).tolist(),
            "task": np.asarray(model.task).tolist(),
            "num_timesteps": int(model.num_timesteps),
            "library": len(getattr(model, "policy_library", ())),
        }
    (out / "expected.json").write_text(json.dumps(expected, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
