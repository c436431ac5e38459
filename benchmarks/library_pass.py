"""Cost of one gradient step with library training: the joint pass against the separate one, and of
``clip_psi_targets``.

The models of ``throughput.py`` (identical sizes on cpesfa/Reacher-v0), each filled with 700 env
steps; ``model.train(5)`` on each in turn (``throughput.interleaved_seconds``), so a drifting machine
slows them alike:

* ``joint``: CPeSFA-SAC with 8 library policies (as after 8 tasks) and ``library_training``: the
  current actor and the fitted library policy through the encoder and the critic in one batch (what
  the package does);
* ``separate``: the same model with the critic step of before, the current actor's loss and
  ``library_loss`` in two passes (the same loss, so the same update up to float rounding);
* ``clip on`` / ``clip off``: CPeSFA-SAC without a library, ``clip_psi_targets`` on (the default) and off.

    python benchmarks/library_pass.py --steps 1500
"""

from __future__ import annotations

import argparse
from typing import Any

import torch as th
from throughput import interleaved_seconds, make, with_library


def separate_critic_step(self: Any, data: Any, ent_coef: th.Tensor, target_of: Any) -> tuple[th.Tensor, Any]:
    """The critic step with the library's loss in a pass of its own."""
    rows = self.critic.actor_rows(self._actor_layers)
    target = target_of(rows)
    chi = self.critic.represent(self._actor_layers, rows=rows)
    critic_loss = self.sf_critic_loss(self._pairs_psi(data, chi), target)
    index = self._sample_library()
    if index is not None:
        critic_loss = critic_loss + self.library_loss(data, ent_coef, index)
    self.critic.optimizer.zero_grad()
    critic_loss.backward()
    self.critic.optimizer.step()
    return critic_loss, chi


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1500, help="timed gradient steps per model")
    args = parser.parse_args()
    th.set_num_threads(1)
    separate = with_library(make("cpesfa_sac", 0))
    separate._critic_step = separate_critic_step.__get__(separate)
    off = make("cpesfa_sac", 0)
    off.clip_psi_targets = False
    models = {
        "joint": with_library(make("cpesfa_sac", 0)),
        "separate": separate,
        "clip on": make("cpesfa_sac", 0),
        "clip off": off,
    }
    for model in models.values():
        model.learn(700)
    elapsed = interleaved_seconds(models, lambda m, n: m.train(n, batch_size=m.batch_size), args.steps, 5)
    for name, seconds in elapsed.items():
        print(f"{name}: {1000 * seconds / args.steps:.2f} ms per gradient step")


if __name__ == "__main__":
    main()
