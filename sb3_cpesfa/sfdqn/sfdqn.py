"""SF-DQN: successor-feature DQN with GPI over the tasks seen (Barreto et al. 2017)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.gradient_step import Params
from sb3_cpesfa.common.sf_losses import sf_td_loss
from sb3_cpesfa.common.value_based import SFValueAlgorithm
from sb3_cpesfa.common.value_ranges import COMPILE_SETTING, Check, one_of
from sb3_cpesfa.sfdqn.policies import GPISFNetwork, SFDQNPolicy
from sb3_cpesfa.tasks import validate_task

TargetAction = Literal["gpi", "greedy"]
TARGET_ACTIONS: tuple[str, ...] = ("gpi", "greedy")


class SFDQN(SFValueAlgorithm):
    """
    Successor-feature DQN with GPI (Barreto et al. 2017, "Successor Features for Transfer in
    Reinforcement Learning", SFQL with deep networks; the paper's "SFs" baseline, Table 4).

    The model keeps one ψ network per task seen, ``ψ_i(s) ∈ R^(|A| x d)`` (heads of
    :class:`~sb3_cpesfa.sfdqn.policies.GPISFNetwork`), and acts ε-greedily (SB3's DQN exploration)
    with respect to GPI: ``argmax_a max_i ψ_i(s, a)ᵀw`` for the current task w.

    :meth:`set_task` with a new w appends a ψ head, a copy of the head of the task being left (so a new
    task starts from the previous task's ψ); a task seen before (equal up to float rounding) gets its
    own head back. Only the current task's head is trained, with the per-component TD loss
    ``ψ_t(s, a) ≈ φ + γ(1 - done) ψ⁻_t(s', a*)`` (ψ⁻: the target network), where a* is

    * ``target_action="gpi"`` (default, as Barreto et al.'s SFQL): the GPI action
      ``argmax_a max_i ψ⁻_i(s', a)ᵀw``, so ψ_t evaluates the GPI policy that acts and so improves on
      every stored policy;
    * ``"greedy"``: the greedy action of ψ⁻_t alone under w (plain SF-Q-learning of the current head).

    The other heads stay frozen: Barreto et al. also update the head of the stored policy GPI chose at
    each state, which needs that choice stored with every transition; it is left out here.

    :param policy: ``"MlpPolicy"`` or a :class:`SFDQNPolicy` subclass.
    :param env: An SF task env with a ``Discrete`` action space, or its id.
    :param task: First task weights (default: the env's current task).
    :param target_action: ``"gpi"`` or ``"greedy"``, see above.
    :param compile_update: Run each gradient step as a ``torch.compile`` program
        (:mod:`sb3_cpesfa.common.gradient_step`): the same update up to float rounding; ``True``,
        ``False`` or ``"auto"`` (as CPeSFA-SAC's option). It needs Adam (any number of parameter
        groups; no amsgrad, maximize or weight decay). The first step of every head compiles that
        head's program (seconds to tens of seconds).
    :param learning_rate: Learning rate (paper Table 4).
    :param batch_size: Minibatch size (paper Table 4).
    :param kwargs: Passed to :class:`~sb3_cpesfa.common.value_based.SFValueAlgorithm`
        (``exploration_restart``: ε restarts at every task switch, the default) and
        :class:`stable_baselines3.DQN` (``gamma``, ``exploration_*``,
        ``target_update_interval``, ``policy_kwargs`` with ``net_arch`` (default [256, 256]), ...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": SFDQNPolicy}
    sf_log_keys: ClassVar[Mapping[str, str]] = {"loss": "sf/psi_loss_task"}  # the current head's ψ TD loss
    policy: SFDQNPolicy
    q_net: GPISFNetwork
    q_net_target: GPISFNetwork
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {
        **SFValueAlgorithm.hyperparameter_checks,
        "compile_update": COMPILE_SETTING,
        "target_action": one_of(TARGET_ACTIONS),
    }

    def __init__(
        self,
        policy: str | type[SFDQNPolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        target_action: TargetAction = "gpi",
        compile_update: bool | str = False,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy,
            env,
            task=task,
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **kwargs,
        )
        self.target_action = target_action
        self.compile_update = compile_update
        #: The task of each ψ head, shape (n_heads, phi_dim); ``None`` before the first task.
        self.sf_tasks: np.ndarray | None = None
        #: The head of the current task.
        self.head = 0
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        # A loaded model rebuilds one head per stored task before its weights are loaded.
        n_heads = 1 if self.sf_tasks is None else len(self.sf_tasks)
        self.policy_kwargs = {**self.policy_kwargs, "n_heads": n_heads}
        super()._setup_model()

    def task_index(self, w: object) -> int | None:
        """
        The head trained for a task.

        :param w: Task weights, shape (phi_dim,).
        :return: The index of its head, or ``None`` for a task not seen yet.
        :raises ValueError: for weights of another shape, non-numbers or non-finite values.
        """
        weights = validate_task(w, self.phi_dim)
        if self.sf_tasks is None:
            return None
        matches = np.flatnonzero(np.isclose(self.sf_tasks, weights, rtol=1e-6, atol=1e-9).all(axis=1))
        return int(matches[0]) if len(matches) else None

    def _on_task_changed(self) -> None:
        index = self.task_index(self.task)
        if self.sf_tasks is None:  # the first task takes the first head
            index, self.sf_tasks = 0, self.task[None].copy()
        elif index is None:  # a new task starts from a copy of the previous task's ψ
            index = self.policy.add_head(source=self.head)
            self.sf_tasks = np.vstack([self.sf_tasks, self.task])
        self.head = index
        super()._on_task_changed()

    @property
    def n_heads(self) -> int:
        """Number of ψ heads (tasks seen)."""
        return self.q_net.n_heads

    def td_loss(self, data: PhiReplayBufferSamples, w: th.Tensor, head: int) -> th.Tensor:
        """
        The per-component TD loss of head ``head`` on a minibatch (see the class docstring).

        :param data: A replay sample.
        :param w: The task the target action is chosen for, shape (d,).
        :param head: The head trained.
        :return: The scalar loss.
        """
        rows = th.arange(len(data.phis), device=data.phis.device)
        with th.no_grad():
            if self.target_action == "gpi":
                next_psi = self.q_net_target.psi_all(data.next_observations)  # (batch, n_heads, |A|, d)
                next_actions = (next_psi @ w).max(dim=1).values.argmax(dim=1)  # (batch,)
                next_psi = next_psi[rows, head, next_actions]  # (batch, d)
            else:
                next_psi = self.q_net_target.psi_head(data.next_observations, head)  # (batch, |A|, d)
                next_psi = next_psi[rows, (next_psi @ w).argmax(dim=1)]  # (batch, d)
            target = data.phis + self.gamma * (1.0 - data.dones) * next_psi
        psi = self.q_net.psi_head(data.observations, head)  # (batch, |A|, d)
        psi = psi[rows, data.actions.long().reshape(-1)]  # (batch, d)
        return sf_td_loss(psi.unsqueeze(1), target)  # the vector loss

    def _loss(self, data: PhiReplayBufferSamples) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        loss = self.td_loss(data, self.q_net.task, self.head)
        return loss, {"loss": loss.detach()}

    def _describe_key(self, key: object) -> str:
        return f"of ψ head {key}"

    def _trained(self) -> tuple[int, Params]:
        """The current head's step trains the features extractor and that head (one program per head)."""
        head = int(self.head)
        trained = self._trained_of.get(head)
        if trained is None:
            q_net = self.q_net
            ids = {id(p) for m in (q_net.features_extractor, q_net.heads[head]) for p in m.parameters()}
            trained = {name: p for name, p in self._losses.named_parameters() if id(p) in ids}
            self._trained_of[head] = trained
        return head, trained
