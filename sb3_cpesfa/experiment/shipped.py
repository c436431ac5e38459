"""The hyperparameters the package ships for an algorithm on an env, as constructor keyword arguments."""

from __future__ import annotations

from typing import Any

from sb3_cpesfa.env_records import find_env_record, known_env_names
from sb3_cpesfa.experiment.algos import EnvFacts, check_action_space, check_record_algorithms, get_algo
from sb3_cpesfa.experiment.config import model_kwargs, resolve_config
from sb3_cpesfa.experiment.env_specs import EnvSpec, phi_dim
from sb3_cpesfa.experiment.errors import ConfigError


def shipped_hyperparameters(algo: str, env_id: str) -> dict[str, Any]:
    """
    The keyword arguments that build ``algo``'s model for an env as ``cpesfa train`` builds it, from
    the package's hyperparameter file ``zoo_configs/<algo>.yml`` (or, for an env that file does not
    name, the env record's hyperparameters for the algorithm, else the algorithm's defaults), the
    algorithm's own defaults and fixed values. They are ready for the class:
    ``CPeSFASAC(env=env, **shipped_hyperparameters("cpesfa_sac", "cpesfa/Reacher-v0"))``.

    ``policy`` is among them; ``policy_kwargs.activation_fn`` names are classes, ``train_freq`` lists
    tuples, and rl-zoo3's ``noise_type``/``noise_std`` an ``action_noise`` object. The env is built once,
    to check that the algorithm acts in its action space and to size the noise. rl-zoo3's
    ``n_timesteps`` and ``callback`` and the run settings (``steps_per_task``, ``eval_freq``,
    ``eval_episodes``, ``n_envs``) are left out: they are not constructor arguments.

    :param algo: An algorithm name, e.g. ``"cpesfa_sac"`` (as ``cpesfa train --algo``).
    :param env_id: The id of an env record, e.g. ``"cpesfa/Reacher-v0"``, or its alias (``"reacher"``).
    :return: The constructor keyword arguments (a new dict: change it freely).
    :raises ConfigError: (a ``ValueError``) for an unknown algorithm or env, naming those that exist; for
        an algorithm that cannot act in the env's action space; for invalid hyperparameters.
    """
    spec = get_algo(algo)
    record = find_env_record(env_id)
    if record is None:
        raise ConfigError(
            f"No shipped hyperparameters for the env {env_id!r}: it has no env record. The envs: "
            f"{known_env_names()}."
        )
    check_record_algorithms(record.env_id)
    config = resolve_config(spec, record.env_id)
    env = EnvSpec(record.env_id, record.task_family).make()
    try:
        facts = EnvFacts(phi_dim(env), env.observation_space, env.action_space)
    finally:
        env.close()
    check_action_space(spec, record.env_id, facts.action_space)
    return model_kwargs(spec, config, facts)
