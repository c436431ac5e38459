"""The algorithms the CLI can train, by CLI name: a registry that one entry per algorithm extends."""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from sb3_cpesfa.common.buffers import PhiReplayBuffer
from sb3_cpesfa.common.saved_class import class_path
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.cpesfa_sac.policies import DEFAULT_NET_ARCH
from sb3_cpesfa.env_records import find_env_record
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.saved_models import SavedModel
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sac_relabel import SACRelabel
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC


@dataclass(frozen=True)
class EnvFacts:
    """
    What an algorithm entry may derive constructor arguments from.

    :param phi_dim: The env's number of successor features d.
    :param observation_space: The env's observation space.
    :param action_space: The env's action space.
    """

    phi_dim: int
    observation_space: spaces.Space
    action_space: spaces.Space


def _frozen(mapping: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


@dataclass(frozen=True)
class AlgoSpec:
    """
    One algorithm of the registry.

    :param name: The name (``--algo``), as rl-zoo3 names algorithms (``cpesfa_sac``): the name of its
        ``zoo_configs/<name>.yml``, of its run folders ``<log_folder>/<name>/`` and of its rl_zoo3
        ``ALGOS`` entry (:mod:`sb3_cpesfa.zoo`).
    :param algo_class: The SB3 algorithm class.
    :param summary: One line for ``cpesfa list``.
    :param action_spaces: The action space types it supports; left out, those the class checks for
        (``action_space_types`` of :class:`~sb3_cpesfa.common.sf_model.SFModel`).
    :param defaults: Config-level hyperparameters (YAML values) under the zoo_configs entry, used
        in full for an env the file has no entry for.
    :param fixed: Hyperparameters (YAML values) that make this algorithm what it is (e.g. ``sf_sac``
        is CPeSFA-SAC with ``policy_kwargs.repr_dim: 0``); a config may repeat them but not change them.
    :param saved_check: An extra test of a saved model, for algorithms that share a policy class.
    :param policy: The policy alias to build.
    :param policy_library: Whether its models keep a policy library that GPI acts over
        (``cpesfa eval --gpi``, ``cpesfa train --eval-gpi``).
    """

    name: str
    algo_class: type[BaseAlgorithm]
    summary: str
    action_spaces: tuple[type[spaces.Space], ...] = ()
    defaults: Mapping[str, Any] = field(default_factory=_frozen)
    fixed: Mapping[str, Any] = field(default_factory=_frozen)
    saved_check: Callable[[SavedModel], bool] | None = None
    policy: str = "MlpPolicy"
    policy_library: bool = False

    def __post_init__(self) -> None:
        if not self.action_spaces:
            checked = getattr(self.algo_class, "action_space_types", ())
            if not checked:
                raise TypeError(
                    f"AlgoSpec {self.name!r}: {self.algo_class.__name__} checks no action space itself "
                    "(no `action_space_types`): give `action_spaces`."
                )
            object.__setattr__(self, "action_spaces", tuple(checked))

    @property
    def policy_class(self) -> type[BasePolicy]:
        """The policy class that :attr:`policy` names."""
        return self.algo_class.policy_aliases[self.policy]

    def supports(self, action_space: spaces.Space) -> bool:
        """
        :param action_space: An env's action space.
        :return: Whether this algorithm can act in it.
        """
        return isinstance(action_space, self.action_spaces)

    def matches(self, saved: SavedModel) -> bool:
        """
        Whether a saved model was trained by this algorithm: by the algorithm class the zip records,
        else (SB3's own algorithms, older zips) by its policy class.

        :param saved: The facts read from the model's zip.
        :return: True if the class matches and :attr:`saved_check` (if any) agrees.
        """
        if saved.algorithm_class is not None:
            algo = self.algo_class
            if saved.algorithm_class != class_path(algo):
                return False
            return self.saved_check is None or self.saved_check(saved)
        policy = self.policy_class
        if saved.policy_module != policy.__module__:
            return False
        if saved.policy_name is not None and saved.policy_name != policy.__name__:
            return False
        return self.saved_check is None or self.saved_check(saved)

    def constructor_defaults(self) -> dict[str, Any]:
        """
        The defaults of :attr:`algo_class`'s constructor that a ``config.yml`` can hold (plain YAML
        values: text, numbers, booleans, ``None``), through the classes it passes ``**kwargs`` to
        (CPeSFA-SAC's ``target_entropy`` is SAC's ``"auto"``). A config that leaves a key out trains
        with this value, so a run that left it out and one that sets it to this value are the same.

        :return: Parameter name -> default.
        """
        defaults: dict[str, Any] = {}
        for cls in self.algo_class.__mro__:
            if "__init__" not in vars(cls) or cls is object:
                continue
            parameters = inspect.signature(vars(cls)["__init__"]).parameters.values()
            for p in parameters:
                plain = p.default is None or isinstance(p.default, (str, int, float, bool))
                if p.default is not p.empty and plain:
                    defaults.setdefault(p.name, p.default)
            if not any(p.kind is p.VAR_KEYWORD for p in parameters):
                break
        return defaults

    def action_space_names(self) -> str:
        """The supported action space types as text, e.g. ``"Box"``."""
        return ", ".join(space.__name__ for space in self.action_spaces)


#: The registry: CLI name -> algorithm. Add one with :func:`register_algo`.
ALGOS: dict[str, AlgoSpec] = {}


def register_algo(spec: AlgoSpec) -> AlgoSpec:
    """
    Add an algorithm to the registry.

    :param spec: The entry.
    :return: The same entry.
    :raises ValueError: if its name is taken.
    """
    if spec.name in ALGOS:
        raise ValueError(f"An algorithm named {spec.name!r} is already registered.")
    ALGOS[spec.name] = spec
    return spec


def get_algo(name: str) -> AlgoSpec:
    """
    Look up an algorithm by name, in any case; ``-`` may stand for ``_`` (``cpesfa-sac``, the spelling
    of earlier versions, and ``SAC`` are ``cpesfa_sac`` and ``sac``).

    :param name: E.g. ``"cpesfa_sac"``.
    :return: Its entry.
    :raises ConfigError: for an unknown name (with the closest names).
    """
    key = name.strip().lower().replace("-", "_")
    if key in ALGOS:
        return ALGOS[key]
    close = difflib.get_close_matches(key, list(ALGOS), n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise ConfigError(f"Unknown algorithm {name!r}.{hint} Available: {', '.join(ALGOS)}.")


def check_action_space(spec: AlgoSpec, env_id: str, action_space: spaces.Space) -> None:
    """
    :param spec: The algorithm.
    :param env_id: The env's id (for the message).
    :param action_space: The env's action space.
    :raises ConfigError: if the algorithm cannot act in it, naming the algorithms that can.
    """
    if spec.supports(action_space):
        return
    able = [name for name, other in ALGOS.items() if other.supports(action_space)]
    kind = type(action_space).__name__
    which = (
        f"algorithms for {kind} actions: {', '.join(able)}"
        if able
        else f"no algorithm for {kind} actions yet"
    )
    raise ConfigError(
        f"{spec.name} does not support the {kind} action space of {env_id} "
        f"(it needs {spec.action_space_names()}); {which}."
    )


def check_record_algorithms(env_id: str) -> None:
    """
    :param env_id: An env id.
    :raises ConfigError: if the env's record gives hyperparameters for an algorithm that is not
        registered (a misspelt name would leave them unused).
    """
    record = find_env_record(env_id)
    unknown = [] if record is None else sorted(set(record.hyperparams) - set(ALGOS))
    if unknown:
        raise ConfigError(
            f"The env record of {env_id} gives hyperparameters for {', '.join(map(repr, unknown))}, which "
            f"is not a registered algorithm; the algorithms: {', '.join(ALGOS)}."
        )


def keeps_policy_library(model: object) -> bool:
    """
    :param model: A built or loaded model.
    :return: Whether it keeps a policy library that GPI can act over (``gpi_predict``).
    """
    return callable(getattr(model, "gpi_predict", None)) and bool(getattr(model, "keeps_library", False))


def library_algo_names() -> list[str]:
    """:return: The registered algorithms whose models keep a policy library (GPI can act with them)."""
    return [name for name, spec in ALGOS.items() if spec.policy_library]


def algo_of_saved_model(saved: SavedModel) -> AlgoSpec:
    """
    The registered algorithm that trained a saved model.

    :param saved: The facts read from its zip.
    :return: The algorithm.
    :raises ConfigError: if no registered algorithm matches.
    """
    for spec in ALGOS.values():
        if spec.matches(saved):
            return spec
    if saved.algorithm_class is not None:
        found = f"its algorithm class is {saved.algorithm_class}"
    else:
        found = f"its policy class is {saved.policy_module}.{saved.policy_name or '?'}"
    raise ConfigError(
        f"{saved.path} was not saved by a supported algorithm ({found}); supported: {', '.join(ALGOS)}."
    )


def _has_phi_buffer(saved: SavedModel) -> bool:
    return saved.replay_buffer_module == PhiReplayBuffer.__module__


def _repr_dim_is_zero(saved: SavedModel) -> bool:
    return saved.policy_kwargs.get("repr_dim") == 0


#: CPeSFASAC's default network sizes, given to the plain-SAC baselines too (their learning rate and
#: batch size are SB3's SAC defaults, as CPeSFASAC's are), so that an env without a zoo_configs entry
#: still compares like with like.
CPESFA_SAC_SIZES: Mapping[str, Any] = _frozen(
    {"policy_kwargs": {"net_arch": {key: list(sizes) for key, sizes in DEFAULT_NET_ARCH.items()}}}
)

#: What an ablation without the policy representation fixes and how its saved models are told apart.
WITHOUT_CHI: dict[str, Any] = {
    "fixed": _frozen({"policy_kwargs": {"repr_dim": 0}}),
    "saved_check": _repr_dim_is_zero,
}

register_algo(
    AlgoSpec(
        name="cpesfa_sac",
        algo_class=CPeSFASAC,
        summary="CPeSFA-SAC: SF critic ψ(s, a, χπ) with the actor's own policy representation",
        policy_library=True,
        saved_check=lambda saved: not _repr_dim_is_zero(saved),
    )
)
register_algo(
    AlgoSpec(
        name="sf_sac",
        algo_class=CPeSFASAC,
        summary="CPeSFA-SAC without policy representation (repr_dim 0): what OPR adds",
        **WITHOUT_CHI,
    )
)
register_algo(
    AlgoSpec(
        name="sf_sac_gpi",
        algo_class=SFGPISAC,
        summary="SF-SAC keeping one actor and one ψ network per task, acting by GPI over them",
        policy_library=True,
        fixed=_frozen({"policy_kwargs": {"repr_dim": 0}}),
    )
)
register_algo(
    AlgoSpec(
        name="sac",
        algo_class=SAC,
        action_spaces=(spaces.Box,),
        summary="SB3 SAC as is: its buffer keeps old rewards after a task switch (naive baseline)",
        defaults=CPESFA_SAC_SIZES,
        saved_check=lambda saved: not _has_phi_buffer(saved),
    )
)
register_algo(
    AlgoSpec(
        name="sac_relabel",
        algo_class=SACRelabel,
        summary="SB3 SAC with the φ replay buffer: rewards relabelled for the current task",
        defaults=CPESFA_SAC_SIZES,
        saved_check=_has_phi_buffer,
    )
)
register_algo(
    AlgoSpec(
        name="cpesfa_discrete",
        algo_class=CPeSFADiscreteSAC,
        summary="CPeSFA-Discrete: discrete SAC with the SF critic ψ(s, ·, χπ) and OPR",
        policy_library=True,
        saved_check=lambda saved: not _repr_dim_is_zero(saved),
    )
)
register_algo(
    AlgoSpec(
        name="sf_discrete",
        algo_class=CPeSFADiscreteSAC,
        summary="CPeSFA-Discrete without policy representation (repr_dim 0): what OPR adds",
        **WITHOUT_CHI,
    )
)
register_algo(
    AlgoSpec(
        name="sfdqn",
        algo_class=SFDQN,
        summary="SF-DQN: one ψ per task seen, acting by GPI (Barreto et al. 2017)",
    )
)
register_algo(
    AlgoSpec(
        name="pesfa",
        algo_class=PeSFA,
        summary="PeSFA: value-based ψ(s, a, χπ) with a surface policy representation",
    )
)


def algo_defaults(name: str) -> dict[str, Any]:
    """
    :param name: An algorithm's name (an unknown name has none).
    :return: Its constructor defaults (:meth:`AlgoSpec.constructor_defaults`), empty for an unknown name.
    """
    try:
        return get_algo(name).constructor_defaults()
    except ConfigError:
        return {}
