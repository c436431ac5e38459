"""SF-DQN's gradient step as one compiled program (its opt-in ``compile_update``).

The step of ``SFValueAlgorithm._gradient_step`` for SF-DQN: the gradient of :meth:`SFDQN.td_loss
<sb3_cpesfa.sfdqn.SFDQN.td_loss>` over the trained head's parameters (``torch.func.grad_and_value``
through ``torch.func.functional_call``, so the network's own code computes it), clipped to
``max_grad_norm`` as ``torch.nn.utils.clip_grad_norm_`` clips it, and the optimizer's Adam on each
parameter group's share. Only the current task's head (and a shared features extractor, if it has
parameters) is trained, as in the eager step, where the other heads get no gradient and Adam skips
them. One program per head (a task switch compiles the new head's at its first step).
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import torch as th
from torch import nn
from torch.func import functional_call, grad_and_value

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.compiled_program import CompiledProgram, adam_step, refusal

Params = dict[str, th.Tensor]


class _TDLoss(nn.Module):
    """The model's ``td_loss`` as a module over its Q-network (shared, not copied), so that
    ``functional_call`` can put the tensors being differentiated in place of its parameters."""

    def __init__(self, model: Any) -> None:
        super().__init__()
        self.q_net = model.q_net
        self._td_loss = model.td_loss  # reads model.q_net: the module above

    def forward(self, *args: Any) -> th.Tensor:
        """:param args: ``td_loss``'s arguments."""
        return self._td_loss(*args)


class CompiledSFDQNUpdate(CompiledProgram):
    """
    An SFDQN model's gradient step as one ``torch.compile`` program per head (``compile_update``).

    :param model: The model (an ``SFDQN``).
    """

    def __init__(self, model: Any) -> None:
        self.losses = _TDLoss(model)
        self._trained_of: dict[int, list[tuple[str, int, th.Tensor]]] = {}  # per head (see _trained)
        super().__init__(model)

    def _describe(self, key: Hashable) -> str:
        return f"SFDQN's gradient step of ψ head {key}"

    def _parts(self, model: Any) -> tuple[Any, ...]:
        return (model, model.q_net, model.q_net_target, model.policy.optimizer)

    @staticmethod
    def reason_not_supported(model: Any) -> str | None:
        """
        :param model: An SFDQN model.
        :return: Why its update cannot be compiled, or ``None`` when it can.
        """
        return refusal([model.policy.optimizer], one_group=False)

    def _trained(self, head: int) -> list[tuple[str, int, th.Tensor]]:
        """
        The parameters a step of ``head`` trains: name in :class:`_TDLoss`, optimizer group, tensor
        (cached per head; a new head adds parameters, it replaces none).
        """
        trained = self._trained_of.get(head)
        if trained is None:
            q_net = self.model.q_net
            ids = {id(p) for m in (q_net.features_extractor, q_net.heads[head]) for p in m.parameters()}
            groups = self.model.policy.optimizer.param_groups
            group_of = {id(p): g for g, group in enumerate(groups) for p in group["params"]}
            trained = [
                (name, group_of[id(p)], p) for name, p in self.losses.named_parameters() if id(p) in ids
            ]
            self._trained_of[head] = trained
        return trained

    def _step(
        self, head: int, data: PhiReplayBufferSamples, w: th.Tensor, rates: list[th.Tensor], max_norm: float
    ) -> th.Tensor:
        """SFDQN's gradient step on head ``head``; returns the loss."""
        trained = self._trained(head)
        params: Params = {name: p for name, _, p in trained}

        def objective(values: Params) -> th.Tensor:
            return functional_call(self.losses, values, (data, w, head), strict=False)

        grads, loss = grad_and_value(objective)(params)
        gradients = [grads[name] for name, _, _ in trained]
        # torch.nn.utils.clip_grad_norm_: the 2-norm of all gradients, every gradient scaled by
        # min(1, max_norm / (norm + 1e-6)).
        total = th.linalg.vector_norm(th.stack([th.linalg.vector_norm(g) for g in gradients]))
        scale = th.clamp(max_norm / (total + 1e-6), max=1.0)
        gradients = [g * scale for g in gradients]
        optimizer = self.model.policy.optimizer
        for group, rate in enumerate(rates):
            members = [k for k, (_, g, _) in enumerate(trained) if g == group]
            if members:
                adam_step(
                    optimizer, group, rate, [trained[k][2] for k in members], [gradients[k] for k in members]
                )
        return loss

    def __call__(self, data: PhiReplayBufferSamples) -> dict[str, float] | None:
        """
        One gradient step on a replay sample, as ``SFDQN._gradient_step`` computes it.

        :param data: The sample.
        :return: The values to log; ``None``, nothing done, while a trained parameter has no Adam
            state yet (a new head's first step): the caller takes that step eagerly.
        """
        model = self.model
        head = int(model.head)
        optimizer = model.policy.optimizer
        if not all(p in optimizer.state for _, _, p in self._trained(head)):
            return None
        rates = self._rate_tensors(tuple(float(group["lr"]) for group in optimizer.param_groups))
        loss = self._run(head, head, data, model.q_net.task, rates, float(model.max_grad_norm))
        return {"loss": float(loss)}
