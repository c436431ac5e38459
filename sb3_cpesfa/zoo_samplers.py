"""Optuna samplers of the package's algorithms for rl-zoo3's hyperparameter search
(``python -m sb3_cpesfa.zoo train -optimize``): :func:`sb3_cpesfa.zoo.register` adds them to rl_zoo3's
``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER``, where rl_zoo3 keeps its own.

A sampler suggests each value of its algorithm's search space (:data:`SEARCH_SPACES`) on an Optuna trial
and returns the constructor arguments they give (:func:`convert_params`); the converter turns a trial's
params into the same arguments (rl_zoo3's ``--storage … --study-name … --trial-id N``). Sampled arguments
replace those of the hyperparameter file (``policy_kwargs`` as a whole, as rl_zoo3's own samplers do,
with the values that make the algorithm what it is, e.g. ``sf_sac``'s ``repr_dim`` 0); the file's other
arguments (``target_entropy``, ``n_steps``, action noise, ...) and its ``callback`` stay as they are.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

#: Suggests one value on a trial, under the given name.
Suggest = Callable[["optuna.Trial", str], Any]


def log_uniform(low: float, high: float) -> Suggest:
    """
    :param low: The smallest value.
    :param high: The largest value.
    :return: A float drawn on a log scale between them.
    """
    return lambda trial, name: trial.suggest_float(name, low, high, log=True)


def uniform(low: float, high: float) -> Suggest:
    """
    :param low: The smallest value.
    :param high: The largest value.
    :return: A float drawn between them.
    """
    return lambda trial, name: trial.suggest_float(name, low, high)


def integers(low: int, high: int) -> Suggest:
    """
    :param low: The smallest value.
    :param high: The largest value.
    :return: An integer between them, both included.
    """
    return lambda trial, name: trial.suggest_int(name, low, high)


def one_of(*choices: Any) -> Suggest:
    """
    :param choices: The values (numbers or text).
    :return: One of them.
    """
    return lambda trial, name: trial.suggest_categorical(name, list(choices))


#: The actor's (``pi``) and the SF critic's (``qf``) hidden layers, by the name a trial's ``net_arch`` takes.
NET_ARCHS: Mapping[str, Mapping[str, list[int]]] = {
    "small": {"pi": [64, 64], "qf": [64, 64]},
    "medium": {"pi": [64, 64], "qf": [256, 256]},  # the package's default
    "big": {"pi": [256, 256], "qf": [256, 256]},
}
#: The policy encoder's hidden layers (OPR), by the name a trial's ``encoder_arch`` takes.
ENCODER_ARCHS: Mapping[str, list[int]] = {"small": [16, 16], "medium": [32, 32], "big": [64, 64]}

#: What every SF actor-critic searches: γ as 1 - γ, the batch size as a power of 2, the networks by name.
SF_SAC_SPACE: Mapping[str, Suggest] = {
    "one_minus_gamma": log_uniform(0.001, 0.1),
    "learning_rate": log_uniform(1e-4, 3e-3),
    "batch_size_pow": integers(5, 9),
    "tau": log_uniform(0.001, 0.05),
    "buffer_size": one_of(10_000, 100_000, 1_000_000),
    "net_arch": one_of(*NET_ARCHS),
    "sf_loss": one_of("vector", "scalar", "both"),
}
#: What an algorithm with a policy representation and a policy library searches on top.
OPR_SPACE: Mapping[str, Suggest] = {
    "repr_dim": one_of(8, 16, 32, 64),
    "encoder_arch": one_of(*ENCODER_ARCHS),
    "library_size": one_of(4, 8, 16, 32),
    "library_batch": integers(1, 4),
    "library_train_freq": integers(1, 4),
}
#: The search space of each algorithm with a sampler: trial param name -> how it is drawn.
SEARCH_SPACES: Mapping[str, Mapping[str, Suggest]] = {
    "cpesfa_sac": {**SF_SAC_SPACE, **OPR_SPACE},
    "sf_sac": SF_SAC_SPACE,
    "cpesfa_discrete": {**SF_SAC_SPACE, **OPR_SPACE, "target_entropy_ratio": uniform(0.3, 0.98)},
    "sf_discrete": {**SF_SAC_SPACE, "target_entropy_ratio": uniform(0.3, 0.98)},
}
#: Trial params that go into ``policy_kwargs``, with the tables that turn a name into layer widths.
_POLICY_PARAMS: Mapping[str, Mapping[str, Any] | None] = {
    "net_arch": NET_ARCHS,
    "repr_dim": None,
    "encoder_arch": ENCODER_ARCHS,
}


def convert_params(algo: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """
    The constructor arguments that a trial's params give.

    :param algo: The algorithm (a key of :data:`SEARCH_SPACES`).
    :param params: The trial's params (``trial.params``: names and values of the search space).
    :return: The arguments: ``gamma``, ``batch_size``, ``policy_kwargs`` (with the algorithm's fixed
        values) and the other params as they are.
    """
    from sb3_cpesfa.experiment.algos import get_algo

    hyperparams = dict(params)
    if "one_minus_gamma" in hyperparams:
        hyperparams["gamma"] = 1 - hyperparams.pop("one_minus_gamma")
    if "batch_size_pow" in hyperparams:
        hyperparams["batch_size"] = 2 ** hyperparams.pop("batch_size_pow")
    policy_kwargs: dict[str, Any] = {}
    for key, table in _POLICY_PARAMS.items():
        if key in hyperparams:
            value = hyperparams.pop(key)
            policy_kwargs[key] = value if table is None else _copy(table[value])
    fixed = dict(get_algo(algo).fixed)
    policy_kwargs.update(fixed.pop("policy_kwargs", {}))
    return {**hyperparams, **fixed, "policy_kwargs": policy_kwargs}


def _copy(sizes: Any) -> Any:
    """Layer widths as new lists (a dict of lists, or a list), so that no model shares the tables'."""
    return {key: list(value) for key, value in sizes.items()} if isinstance(sizes, Mapping) else list(sizes)


def sample_params(
    algo: str, trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """
    An rl_zoo3 sampler: draw the algorithm's search space on a trial.

    :param algo: The algorithm (a key of :data:`SEARCH_SPACES`).
    :param trial: The Optuna trial.
    :param n_actions: rl_zoo3's action dimension (unused: no search space depends on it).
    :param n_envs: rl_zoo3's number of training envs (unused).
    :param additional_args: rl_zoo3's HER settings (unused: the package's algorithms take no HER buffer).
    :return: The constructor arguments (:func:`convert_params`).
    """
    params = {name: suggest(trial, name) for name, suggest in SEARCH_SPACES[algo].items()}
    hyperparams = convert_params(algo, params)
    for key in ("gamma", "batch_size"):  # rl_zoo3's samplers show these in the study's report too
        trial.set_user_attr(key, hyperparams[key])
    return hyperparams


def samplers() -> dict[str, Callable[..., dict[str, Any]]]:
    """:return: rl_zoo3 ``HYPERPARAMS_SAMPLER`` entries: algorithm -> sampler."""
    return {algo: functools.partial(sample_params, algo) for algo in SEARCH_SPACES}


def converters() -> dict[str, Callable[[Mapping[str, Any]], dict[str, Any]]]:
    """:return: rl_zoo3 ``HYPERPARAMS_CONVERTER`` entries: algorithm -> converter of a trial's params."""
    return {algo: functools.partial(convert_params, algo) for algo in SEARCH_SPACES}
