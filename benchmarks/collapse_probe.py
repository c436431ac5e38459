"""Diagnose the late collapse of long single-task runs: what runs away when the evaluation return falls.

Trains one model on one task of ``cpesfa/Reacher-v0`` (default task 1) for ``--steps`` env steps and,
every ``--eval-freq`` steps, records next to the evaluation return what the critic and the actor
look like on the latest ``--window`` transitions of the replay buffer:

* ``q_mean`` / ``q_max``: the critic's soft Q of the actor's (deterministic) actions, min over heads;
  ``td_gap``: the mean of Q(s, a) - (r + γ(1 - done) Q(s', a')) on the stored pairs;
* ``psi_mean``: the mean of each ψ component (CPeSFA-SAC only; the last is the entropy part);
* ``ent_coef``, ``log_std``: SAC's α and the actor's mean log standard deviation;
* ``saturated``: the fraction of action components with |tanh| > 0.99 (the squashed Gaussian at its
  bounds), ``action_abs``: their mean magnitude;
* ``obs_abs_max``: the largest |observation| per dimension of the window (the arm's velocities are
  the unbounded ones).

    python benchmarks/collapse_probe.py --algo cpesfa_sac --steps 30000 -o collapse_s0.json
    python benchmarks/collapse_probe.py --algo sac --learning-rate 3e-4 --batch-size 256 --steps 30000
    python benchmarks/collapse_probe.py --algo sac --learning-rate 3e-4 --batch-size 256 --target-entropy 0

Writes the records as JSON (``-o``) and prints one line per evaluation.

With ``--checkpoints RUN_DIR ...`` it trains nothing: it loads each run folder's latest checkpoint
(model and replay buffer, e.g. the one a finished run keeps) and prints the same diagnostics for its
latest transitions, with the run's last evaluation score beside them:

    python benchmarks/collapse_probe.py --checkpoints te0/sac/cpesfa-Reacher-v0_1 te0/sac/cpesfa-Reacher-v0_2
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance
from stable_baselines3 import SAC

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC, task_table
from sb3_cpesfa.common.buffers import PhiReplayBuffer


def critic_q(model: Any, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
    """Soft Q (min over heads) at (obs, actions), and ψ (min head by Q) for CPeSFA-SAC."""
    if isinstance(model, CPeSFASAC):
        chi = model.critic.represent(model._actor_layers)
        psi = model.critic(obs, actions, chi)  # (n, heads, d+1)
        q = psi @ model._task_bar
        head = q.argmin(dim=1)
        return q.min(dim=1).values, psi[th.arange(len(psi)), head]
    return th.min(th.cat(model.critic(obs, actions), dim=1), dim=1).values, None


def diagnostics(model: Any, window: int) -> dict[str, Any]:
    """What the critic and the actor look like on the latest ``window`` transitions."""
    buffer = model.replay_buffer
    end = buffer.pos if not buffer.full else buffer.buffer_size
    index = np.arange(max(0, end - window), end)
    data = buffer._get_samples(index)  # one env: the stored transitions in order
    with th.no_grad():
        actions_pi = model.actor(data.observations, deterministic=True)
        q_pi, psi = critic_q(model, data.observations, actions_pi)
        q_data, _ = critic_q(model, data.observations, data.actions)
        next_actions, next_log_prob = model.actor.action_log_prob(data.next_observations)
        q_next, _ = critic_q(model, data.next_observations, next_actions)
        ent_coef = (
            float(th.exp(model.log_ent_coef.detach()))
            if model.log_ent_coef is not None
            else float(model.ent_coef_tensor)
        )
        target = data.rewards.flatten() + model.gamma * (1 - data.dones.flatten()) * (
            q_next - ent_coef * next_log_prob.flatten()
        )
        _, log_std, _ = model.actor.get_action_dist_params(data.observations)
    obs = buffer.observations[index, 0]
    record = {
        "q_mean": float(q_pi.mean()),
        "q_max": float(q_pi.max()),
        "td_gap": float((q_data - target).mean()),
        "ent_coef": ent_coef,
        "log_std": float(log_std.mean()),
        "saturated": float((actions_pi.abs() > 0.99).float().mean()),
        "action_abs": float(actions_pi.abs().mean()),
        "obs_abs_max": np.abs(obs).max(axis=0).round(3).tolist(),
    }
    if psi is not None:
        record["psi_mean"] = psi.mean(dim=0).round(decimals=3).tolist()
    return record


def diagnose_checkpoints(run_folders: list[Path], window: int) -> list[dict[str, Any]]:
    """The diagnostics of each run folder's latest checkpoint, with its last evaluation's score."""
    from sb3_cpesfa.experiment.algos import get_algo
    from sb3_cpesfa.experiment.checkpoints import latest_checkpoint
    from sb3_cpesfa.experiment.folders import read_run_args, run_args_file
    from sb3_cpesfa.experiment.run_scores import load_finished_runs

    records = []
    for folder in run_folders:
        args_file = run_args_file(folder)
        checkpoint = latest_checkpoint(folder)
        finished, _ = load_finished_runs([folder])
        if args_file is None or checkpoint is None or checkpoint.buffer_path is None or not finished:
            raise SystemExit(f"{folder}: needs a finished run with a checkpoint and its replay buffer.")
        algo_class = get_algo(read_run_args(args_file).algo).algo_class
        model: Any = algo_class.load(checkpoint.model_path, device="cpu")
        model.load_replay_buffer(checkpoint.buffer_path)
        score = float(finished[0].eval_scores[-1])
        record = {"run_folder": str(folder), "steps": checkpoint.steps, "score": score}
        record.update(diagnostics(model, window))
        records.append(record)
        print(json.dumps(record), flush=True)
    return records


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", choices=["cpesfa_sac", "sac"], default="cpesfa_sac")
    parser.add_argument("--task", type=int, default=1)
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--eval-freq", type=int, default=1_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--window", type=int, default=2_000, help="latest transitions to diagnose")
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--target-entropy", default="auto", help="SAC's target entropy: 'auto' (-dim(A)) or a number"
    )
    parser.add_argument(
        "--checkpoints", type=Path, nargs="+", default=None, metavar="RUN_DIR",
        help="diagnose these run folders' latest checkpoints instead of training",
    )  # fmt: skip
    parser.add_argument("-o", "--output", type=Path, default=None)
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.output)
    th.set_num_threads(1)
    if args.checkpoints is not None:
        found = diagnose_checkpoints(args.checkpoints, args.window)
        if args.output is not None:
            args.output.parent.mkdir(parents=True, exist_ok=True)
            args.output.write_text(
                json.dumps({"provenance": script_provenance(), "records": found}, indent=1) + "\n",
                encoding="utf-8",
            )
        return
    env_id = "cpesfa/Reacher-v0"
    w = task_table("reacher")[args.task - 1]
    common = {
        "learning_rate": args.learning_rate,
        "batch_size": args.batch_size,
        "gamma": args.gamma,
        "seed": args.seed,
        "target_entropy": "auto" if args.target_entropy == "auto" else float(args.target_entropy),
        "replay_buffer_class": PhiReplayBuffer,
        "replay_buffer_kwargs": {"phi_dim": len(w), "task": w},
    }
    env = gym.make(env_id)
    env.unwrapped.set_task(w)  # type: ignore[attr-defined]
    if args.algo == "cpesfa_sac":
        model: Any = CPeSFASAC("MlpPolicy", env, **common)
    else:
        model = SAC(
            "MlpPolicy", env, policy_kwargs={"net_arch": {"pi": [64, 64], "qf": [256, 256]}}, **common
        )
    records: list[dict[str, Any]] = []
    bound = float(gym.make(env_id).get_wrapper_attr("upper_bound")(w))
    start = time.perf_counter()
    for done in range(0, args.steps, args.eval_freq):
        model.learn(args.eval_freq, reset_num_timesteps=done == 0)
        returns = []
        eval_env = gym.make(env_id)
        eval_env.unwrapped.set_task(w)  # type: ignore[attr-defined]
        for episode in range(args.eval_episodes):
            obs, _ = eval_env.reset(seed=10_000 + episode)
            total, finished = 0.0, False
            while not finished:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = eval_env.step(action)
                total += float(reward)
                finished = terminated or truncated
            returns.append(total)
        record = {"steps": model.num_timesteps, "score": float(np.mean(returns)) / bound}
        record.update(diagnostics(model, args.window))
        records.append(record)
        print(
            f"{record['steps']:6d} score {record['score']:.3f} Q {record['q_mean']:7.2f}"
            f" (max {record['q_max']:7.2f})"
            f" td_gap {record['td_gap']:+.3f} alpha {record['ent_coef']:.4f} log_std {record['log_std']:+.2f}"
            f" saturated {record['saturated']:.2f} |obs| max {max(record['obs_abs_max']):.1f}",
            flush=True,
        )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        meta = {k: v for k, v in vars(args).items() if k != "output"}  # the file itself: not recorded
        meta.update(task_weights=w.tolist(), bound=bound)
        meta["seconds"] = time.perf_counter() - start
        args.output.write_text(
            json.dumps({"provenance": script_provenance(), "args": meta, "records": records}, indent=1)
            + "\n",
            encoding="utf-8",
        )


if __name__ == "__main__":
    main()
