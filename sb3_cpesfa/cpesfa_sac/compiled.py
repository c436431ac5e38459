"""CPeSFA-SAC's gradient step as one compiled program (the opt-in ``compile_update``).

The eager step runs some 1600 PyTorch operators, each dispatched from Python, with autograd's engine
for three backward passes and three optimizer calls. Here the same step — entropy coefficient,
critic and policy encoder, actor — is one function of the tensors: its gradients are traced into it
(``torch.func.grad_and_value`` over the networks' parameters through ``torch.func.functional_call``,
so the networks' own ``forward`` code and SB3's squashed Gaussian compute it), the optimizers' Adam
is PyTorch's functional ``adam`` on the optimizers' own state (which Adam itself creates in the one
eager step taken before the program's first), and ``torch.compile(fullgraph=True)``
turns it into one inductor program. The Gaussian noise is drawn outside the program with the eager
step's call, so both draw the same numbers; what differs is float rounding (compiled code sums in
other orders and fuses elementwise operations).

It computes the step of CPeSFASAC's ``_gradient_step``, with the policy library's fit when it has one
(``library_training``): the library policies to fit are drawn outside, as the eager step draws them,
and their actors are the live actor's code on their snapshots' parameters. One program is compiled per
number of policies fitted in a step (0 without a library; ``min(library_batch, library size)``).
Compiling, calling and Adam are :mod:`sb3_cpesfa.common.compiled_program`'s (shared with SF-DQN's
program); :class:`CompiledUpdate` adds what the soft actor-critics' programs share (the
entropy-coefficient, critic and actor updates, the library inputs), and CPeSFA-Discrete's program
(:mod:`sb3_cpesfa.cpesfa_discrete.compiled`) is a subclass with its losses.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.sac.policies import Actor
from torch import nn
from torch.func import functional_call, grad_and_value

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.compiled_program import CompiledProgram, adam_step, refusal
from sb3_cpesfa.common.safety import check_finite
from sb3_cpesfa.common.sf_losses import (
    clip_phi_part,
    entropy_coef_loss,
    library_td_loss,
    min_head,
    min_head_per_policy,
    sf_td_loss,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.cpesfa_sac.policies import SFCritic

Params = dict[str, th.Tensor]
#: The library policies a step fits: each one's actor parameters (named as in :class:`_Losses`), the
#: standard normal draws of its next actions, their encoder rows and their tasks w̄.
LibraryInputs = tuple[list[Params], list[th.Tensor | None], th.Tensor, th.Tensor]
#: A policy at a batch of observations: its actions (the squashed Gaussian's) or action probabilities
#: (discrete), and their log π.
PolicyAt = tuple[th.Tensor, th.Tensor]


def squashed_gaussian(actor: Actor, obs: th.Tensor, noise: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    SB3's ``actor.action_log_prob(obs)`` with the standard normal draws given: ``tanh(μ + σ·noise)``
    and its log-probability, computed by the actor's distribution object.

    :param actor: An SB3 SAC actor with a squashed diagonal Gaussian (no gSDE).
    :param obs: Observations, shape (batch, obs_dim).
    :param noise: The draws ``Normal.rsample`` would make, shape (batch, action_dim).
    :return: Actions in [-1, 1] and log π, shapes (batch, action_dim) and (batch,).
    """
    mean, log_std, _ = actor.get_action_dist_params(obs)
    shared = actor.action_dist
    assert isinstance(shared, SquashedDiagGaussianDistribution)
    # A distribution of its own: the actor's keeps its last tensors, which must not be the program's.
    dist = SquashedDiagGaussianDistribution(shared.action_dim, shared.epsilon).proba_distribution(
        mean, log_std
    )
    gaussian = dist.distribution.loc + noise * dist.distribution.scale  # Normal.rsample
    actions = th.tanh(gaussian)
    return actions, dist.log_prob(actions, gaussian)


class _Losses(nn.Module):
    """
    The critic's and the actor's losses as one module over the actor and the critic (shared, not
    copied), so that ``functional_call`` can put the tensors being differentiated in place of either
    network's parameters.
    """

    actor: Actor
    critic: SFCritic

    def __init__(self, actor: Actor, critic: SFCritic) -> None:
        super().__init__()
        self.actor = actor
        self.critic = critic

    def forward(self, which: str, *args: Any) -> Any:
        """:param which: ``"critic"`` (:meth:`critic_loss`), ``"actor"`` (:meth:`actor_loss`) or
        ``"policy"`` (:func:`squashed_gaussian` of the actor: with a library policy's parameters put in
        place of the actor's, that policy's actions)."""
        if which == "critic":
            return self.critic_loss(*args)
        if which == "actor":
            return self.actor_loss(*args)
        return squashed_gaussian(self.actor, *args)

    def critic_loss(
        self,
        rows: th.Tensor | None,
        obs: th.Tensor,
        actions: th.Tensor,
        target: th.Tensor,
        metric: th.Tensor,
        library_rows: th.Tensor | None,
        library_targets: th.Tensor | None,
    ) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
        """
        The SF TD loss of the sampled pairs under this step's χπ, and that χπ (``()`` without one);
        with library policies (their encoder rows and TD targets), their vector loss added, all
        policies encoded and valued in one batched pass as in the eager step.
        """
        encoder = self.critic.encoder
        if library_rows is None or library_targets is None or encoder is None:
            chi = self.critic.represent([], rows=rows)
            return sf_td_loss(self.critic(obs, actions, chi), target, metric), (() if chi is None else (chi,))
        assert rows is not None  # a critic with an encoder reads the actor's rows
        chis = encoder.encode_many(th.cat([library_rows, rows.unsqueeze(0)]))
        psi = self.pairs_psi(obs, actions, chis)  # (k + 1, batch, n_critics, d+1), the current actor last
        loss = sf_td_loss(psi[-1], target, metric) + library_td_loss(psi[:-1], library_targets)
        return loss, (chis[-1],)

    def pairs_psi(self, obs: th.Tensor, actions: th.Tensor, chis: th.Tensor) -> th.Tensor:
        """ψ of the sampled pairs under P policies' χ, shape (P, batch, n_critics, d+1)."""
        return self.critic(obs, actions, chis)

    def actor_loss(
        self,
        both_obs: th.Tensor,
        noise: th.Tensor,
        chi: th.Tensor | None,
        ent_coef: th.Tensor,
        task_bar: th.Tensor,
    ) -> th.Tensor:
        """SAC's actor loss (paper eq. 8) through the ψ heads, from the same draws as the step's."""
        batch = len(both_obs) // 2
        both_actions, both_log_prob = squashed_gaussian(self.actor, both_obs, noise)
        q_pi = self.critic(both_obs[:batch], both_actions[:batch], chi) @ task_bar
        min_q_pi, _ = th.min(q_pi, dim=1, keepdim=True)
        return (ent_coef * both_log_prob[:batch].reshape(-1, 1) - min_q_pi).mean()


class CompiledUpdate(CompiledProgram):
    """
    A CPeSFASAC model's gradient step as one ``torch.compile`` program (the ``compile_update`` option),
    and what other algorithms' programs share: a subclass gives its losses (``losses_class``), its
    policy's terms (:meth:`_policy_step`) and its next ψ (:meth:`_next_psi`, :meth:`_library_next_psi`).
    Compilation happens at the first call (tens of seconds), at the first step that fits library
    policies, and again when a shape, a dtype or a task's size changes.

    :param model: The model (a ``CPeSFASAC``).
    """

    #: The module of the losses the program differentiates.
    losses_class: ClassVar[type[_Losses]] = _Losses

    def __init__(self, model: Any) -> None:
        self.losses = self.losses_class(model.actor, model.critic)
        self._parameters: Params = dict(self.losses.named_parameters())
        names = {id(p): name for name, p in self._parameters.items()}
        actor_trained = [p for group in model.actor.optimizer.param_groups for p in group["params"]]
        self._actor_names = [names[id(p)] for p in actor_trained]
        self._critic_names = [names[id(p)] for p in model._critic_trained_params]
        self._has_state = False  # whether every optimizer has Adam's state (see __call__)
        self._library_params: tuple[object, list[Params]] = (None, [])
        super().__init__(model)

    def _describe(self, key: Hashable) -> str:
        policies = f"{key} library polic{'y' if key == 1 else 'ies'}"
        fits = f"fitting {policies}" if key else "without library policies"
        return f"{type(self.model).__name__}'s gradient step {fits}"

    def _parts(self, model: Any) -> tuple[Any, ...]:
        optimizers = (model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer)
        return (model, model.actor, model.critic, model.critic_target, *optimizers)

    @staticmethod
    def reason_not_supported(model: Any) -> str | None:
        """
        :param model: A CPeSFASAC model.
        :return: Why its update cannot be compiled, or ``None`` when it can.
        """
        if getattr(model, "use_sde", False):
            return "gSDE (use_sde) draws its noise inside the actor"
        if model.actor_chi_grad:
            return "actor_chi_grad differentiates the actor through its own representation"
        return refusal((model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer))

    @staticmethod
    def _adam(
        optimizer: th.optim.Optimizer, lr: th.Tensor, params: list[th.Tensor], grads: list[th.Tensor]
    ) -> None:
        """:func:`~sb3_cpesfa.common.compiled_program.adam_step` of an optimizer of one group."""
        adam_step(optimizer, 0, lr, params, grads)

    def _entropy_step(self, log_prob: th.Tensor, rate: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        The entropy coefficient's update (when α is learned) from this step's log π (SAC's, or its
        expectation for discrete actions): α of this step is the one before its update, as in the
        eager step.

        :return: α and its loss (0 when α is fixed).
        """
        model = self.model
        if model.ent_coef_optimizer is None:
            return model.ent_coef_tensor, th.zeros((), device=model.device)
        log_ent_coef = model.log_ent_coef
        ent_coef = th.exp(log_ent_coef)
        target_entropy = model.target_entropy
        ent_grad, ent_loss = grad_and_value(lambda x: entropy_coef_loss(x, log_prob, target_entropy))(
            log_ent_coef
        )
        self._adam(model.ent_coef_optimizer, rate, [log_ent_coef], [ent_grad])
        return ent_coef, ent_loss

    def _library_policies(self, library: LibraryInputs, next_obs: th.Tensor) -> tuple[list[Any], th.Tensor]:
        """
        The library policies' own output at the next observations (their actions and log π, or their
        action probabilities) and their χ through the target encoder.

        :return: One ``_Losses("policy", ...)`` output per policy, and χ, shape (k, repr_dim).
        """
        library_params, library_noise, library_rows, _ = library
        outputs = [
            functional_call(
                self.losses, params, ("policy", next_obs, *([] if draws is None else [draws])), strict=False
            )
            for params, draws in zip(library_params, library_noise, strict=True)
        ]
        return outputs, self.model.critic_target.encoder.encode_many(library_rows)

    def _critic_step(self, arguments: tuple[Any, ...], rate: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        """
        The critic's and its encoder's update on ``_Losses("critic", *arguments)``
        (:meth:`_Losses.critic_loss`).

        :return: The loss and this step's χπ (before the update; ``None`` without an encoder).
        """
        critic_params: Params = {name: self._parameters[name] for name in self._critic_names}

        def critic_objective(params: Params) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
            return functional_call(self.losses, params, ("critic", *arguments), strict=False)

        grads, (loss, chis) = grad_and_value(critic_objective, has_aux=True)(critic_params)
        self._adam(
            self.model.critic.optimizer, rate, list(critic_params.values()), [grads[n] for n in critic_params]
        )
        return loss, (chis[0] if chis else None)

    def _actor_step(self, arguments: tuple[Any, ...], rate: th.Tensor) -> th.Tensor:
        """
        The actor's update on ``_Losses("actor", *arguments)``, with the critic as it is after its update.

        :return: The actor's loss.
        """
        actor_params: Params = {name: self._parameters[name] for name in self._actor_names}

        def actor_objective(params: Params) -> th.Tensor:
            return functional_call(self.losses, params, ("actor", *arguments), strict=False)

        actor_grads, policy_loss = grad_and_value(actor_objective)(actor_params)
        self._adam(
            self.model.actor.optimizer,
            rate,
            list(actor_params.values()),
            [actor_grads[n] for n in actor_params],
        )
        return policy_loss

    def _step(
        self,
        data: PhiReplayBufferSamples,
        noise: th.Tensor | None,
        task_bar: th.Tensor,
        metric: th.Tensor,
        bounds: th.Tensor | None,
        rates: list[th.Tensor],
        library: LibraryInputs | None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """
        The gradient step: the policy on the sample and α's update (:meth:`_policy_step`), the TD
        targets (:meth:`_sf_targets`), the critic's and its encoder's update, then the actor's with the
        updated ψ heads and this step's χπ as a constant (eq. 8).

        :return: α, the critic's, the actor's and α's losses.
        """
        model = self.model
        critic = model.critic
        ent_coef, ent_loss, next_policy, actor_inputs = self._policy_step(data, noise, rates[2])
        # The target encoder encodes the same actor rows as the online one.
        rows = None if critic.encoder is None else critic.encoder.actor_rows(model._actor_layers)
        target, library_rows, library_targets = self._sf_targets(
            data, next_policy, rows, task_bar, bounds, ent_coef, library
        )
        loss, chi = self._critic_step(
            (rows, data.observations, data.actions, target, metric, library_rows, library_targets), rates[1]
        )
        policy_loss = self._actor_step((*actor_inputs, chi, ent_coef, task_bar), rates[0])
        return ent_coef, loss, policy_loss, ent_loss

    def _policy_step(
        self, data: PhiReplayBufferSamples, noise: th.Tensor | None, rate: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, PolicyAt, tuple[th.Tensor, ...]]:
        """
        The current policy at the sample's observations and next observations (one squashed-Gaussian
        pass over both, on ``noise``), and α's update from its log π.

        :return: α, α's loss, the policy at the next observations (next actions and their log π: what
            the targets take), and the actor loss's arguments before χπ.
        """
        obs = data.observations
        batch = len(obs)
        both_obs = th.cat([obs, data.next_observations])
        assert noise is not None  # _policy_noise's draws
        both_actions, both_log_prob = squashed_gaussian(self.model.actor, both_obs, noise)
        ent_coef, ent_loss = self._entropy_step(both_log_prob[:batch].reshape(-1, 1), rate)
        return ent_coef, ent_loss, (both_actions[batch:], both_log_prob[batch:]), (both_obs, noise)

    def _sf_targets(
        self,
        data: PhiReplayBufferSamples,
        next_policy: PolicyAt,
        rows: th.Tensor | None,
        task_bar: th.Tensor,
        bounds: th.Tensor | None,
        ent_coef: th.Tensor,
        library: LibraryInputs | None,
    ) -> tuple[th.Tensor, th.Tensor | None, th.Tensor | None]:
        """
        The soft SF TD targets of the current policy (``sf_target``) and of the fitted library
        policies (``library_targets``), their φ parts clipped to ``bounds``; the next ψ under each
        policy by :meth:`_next_psi` and :meth:`_library_next_psi`.

        :return: The target, and the library policies' rows and targets (``None`` without a library fit).
        """
        model = self.model
        next_obs, phis, dones = data.next_observations, data.phis, data.dones
        discount = model._bootstrap_discount(data)
        chi_target = model.critic_target.represent([], rows=rows)
        next_psi, next_log_prob = self._next_psi(next_obs, next_policy, chi_target, task_bar)
        target = clip_phi_part(
            soft_sf_target(phis, dones, discount, next_psi, next_log_prob, ent_coef), bounds
        )
        if library is None:
            return target, None, None
        drawn, chi_library = self._library_policies(library, next_obs)
        library_psi, library_log_probs = self._library_next_psi(next_obs, drawn, chi_library, library[3])
        library_targets = clip_phi_part(
            soft_sf_targets(phis, dones, discount, library_psi, library_log_probs, ent_coef), bounds
        )
        return target, library[2], library_targets

    def _next_psi(
        self, next_obs: th.Tensor, next_policy: PolicyAt, chi: th.Tensor | None, task_bar: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        The target critic's ψ at the next observations and the policy's next actions (the head with
        the smallest ψ'ᵀw̄), and their log π.

        :return: Shapes (batch, d+1) and (batch,).
        """
        next_actions, next_log_prob = next_policy
        return min_head(self.model.critic_target(next_obs, next_actions, chi), task_bar), next_log_prob

    def _library_next_psi(
        self, next_obs: th.Tensor, drawn: list[Any], chi_library: th.Tensor, tasks: th.Tensor
    ) -> tuple[th.Tensor, list[th.Tensor]]:
        """
        :meth:`_next_psi` for the fitted library policies at once, each at its own next actions and
        with the head chosen by its own task.

        :param drawn: Each policy's next actions and their log π.
        :return: Shape (k, batch, d+1), and the k log π.
        """
        next_library_actions = th.stack([actions for actions, _ in drawn])  # (k, batch, action_dim)
        psi = self.model.critic_target(next_obs, next_library_actions, chi_library)
        return min_head_per_policy(psi, tasks), [log_prob for _, log_prob in drawn]

    def _target_bounds(self) -> th.Tensor | None:
        """What the φ part of the TD targets is clipped to (``clip_psi_targets``), or ``None``."""
        return self.model._psi_target_bounds_now(self.model.device, th.float32)

    def _policy_noise(self, rows: int) -> th.Tensor | None:
        """
        The standard normal draws of ``rows`` actions of the squashed Gaussian, as ``Normal.rsample``
        draws them in the eager step (the same numbers); ``None`` for a policy that draws nothing.
        """
        model = self.model
        noise = th.empty(rows, model.actor.action_dist.action_dim, device=model.device)
        return noise.normal_()

    def _library_inputs(self, batch: int) -> LibraryInputs | None:
        """
        The library policies this step fits, drawn as the eager step draws them (``_sample_library``'s
        permutation, then each policy's next-action noise in turn), or ``None`` (no library fit).

        :param batch: The sample's size.
        """
        model = self.model
        index = model._sample_library()
        if index is None:
            return None
        tensors = model._library_tensors("actor")  # cached until the library changes
        if self._library_params[0] is not tensors:
            named = [{f"actor.{name}": tensor for name, tensor in policy.items()} for policy in tensors]
            self._library_params = (tensors, named)
        positions = index.tolist()
        noise = [self._policy_noise(batch) for _ in positions]
        params = [self._library_params[1][i] for i in positions]
        return params, noise, model._library_rows()[index], model._library_tasks_bar()[index]

    def __call__(
        self, data: PhiReplayBufferSamples, ent_coef_losses: list[float]
    ) -> tuple[float, float, float] | None:
        """
        One gradient step on a replay sample, as ``CPeSFASAC._gradient_step`` computes it.

        :param data: The sample.
        :param ent_coef_losses: Where the entropy-coefficient loss is logged (when α is learned).
        :return: α, the critic loss and the actor loss; ``None``, nothing done, while an optimizer has
            no state yet (before its first step): the caller takes that step eagerly, and Adam itself
            creates the state the program then updates.
        """
        model = self.model
        if not self._has_state:
            self._has_state = all(
                opt is None or all(p in opt.state for group in opt.param_groups for p in group["params"])
                for opt in (model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer)
            )
            if not self._has_state:
                return None
        noise = self._policy_noise(2 * len(data.observations))
        library = self._library_inputs(len(data.observations))
        optimizers = (model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer)
        rates = self._rate_tensors(
            tuple(0.0 if opt is None else float(opt.param_groups[0]["lr"]) for opt in optimizers)
        )
        metric = model._loss_metric()
        bounds = self._target_bounds()
        ent_coef, critic_loss, actor_loss, ent_loss = self._run(
            0 if library is None else len(library[0]),
            data, noise, model._task_bar, metric, bounds, rates, library,
        )  # fmt: skip
        step = int(model.num_timesteps)
        if model.ent_coef_optimizer is not None:
            check_finite(float(ent_loss), "entropy coefficient loss", step)
            ent_coef_losses.append(float(ent_loss))
        check_finite(float(critic_loss), "critic loss", step)
        return float(ent_coef), float(critic_loss), float(actor_loss)
