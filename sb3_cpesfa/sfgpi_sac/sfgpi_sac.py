"""SF-SAC with one ψ network per stored policy and GPI over them: the peer of one χ-conditioned critic."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs

from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy


class SFGPISAC(CPeSFASAC):
    """
    SF-SAC (the successor-feature critic ψ(s, a) without a policy representation) that keeps, for every
    task it leaves, a snapshot of its actor *and* its critic, and acts by GPI over them (Barreto et al.
    2017, as SF-DQN does with one ψ per task, here with one actor per task for continuous actions).

    It answers the same library API as :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC` (``model.library``,
    ``gpi_predict``, ``gpi_collect_steps``), but values library policy i with its own stored network
    ψ_i, so its memory and its cost per GPI query grow with one critic per policy, where CPeSFA-SAC's
    one critic takes χ_i. The stored ψ_i are frozen; the current critic trains as SF-SAC's.

    :param policy: ``"MlpPolicy"`` or a :class:`~sb3_cpesfa.cpesfa_sac.policies.CPeSFAPolicy` subclass
        (built with ``repr_dim=0``).
    :param env: An SF task env or its id.
    :param kwargs: Passed to :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC` (``library_size``,
        ``library_snapshot_freq``, ``gpi_collect_steps``, ...); ``library_training`` is not available.
    """

    library_stores_critics: ClassVar[bool] = True

    def __init__(
        self,
        policy: str | type[CPeSFAPolicy],
        env: GymEnv | str | None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("library_training"):
            raise ValueError(
                "SFGPISAC keeps a frozen critic per stored policy: library_training is not available "
                "(it is CPeSFA-SAC's way of keeping one χ-conditioned critic right for past policies)."
            )
        kwargs["library_training"] = False
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        if policy_kwargs.get("repr_dim", 0) != 0:
            raise ValueError(
                "SFGPISAC has no policy representation: repr_dim must be 0, "
                f"got {policy_kwargs['repr_dim']!r}."
            )
        policy_kwargs["repr_dim"] = 0
        super().__init__(
            policy, env, policy_kwargs=policy_kwargs, _init_setup_model=_init_setup_model, **kwargs
        )

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        psi = [
            th.func.functional_call(self.critic, params, (obs, actions, None))
            for params in self.library.tensors("critic")
        ]
        if current:
            psi.append(self.critic(obs, actions, None))
        return th.stack(psi)
