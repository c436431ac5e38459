"""Hyperparameters: the package's ``zoo_configs/<algo>.yml`` keyed by env id, merged with ``-params``.

The hyperparameter files are package data (``sb3_cpesfa/zoo_configs/``; the checkout's top-level
``zoo_configs/`` links to the same folder), in rl-baselines3-zoo's format: rl_zoo3 reads them as they are
(``n_timesteps``, ``policy``, ``callback`` and constructor arguments). An env that an algorithm's file
does not name trains with that algorithm's defaults, or with the hyperparameters its env record gives
for the algorithm (:attr:`~sb3_cpesfa.env_records.EnvRecord.hyperparams`). The run settings of
``cpesfa train`` (``steps_per_task``, ``eval_freq``, ``eval_episodes``) are kept apart, in the env's
record, so that nothing rl_zoo3 passes to a constructor is a run setting.

Everything is data: YAML is read with a safe loader, values given on the command line are YAML scalars
or flow mappings (``policy_kwargs:{net_arch:[16],repr_dim:4}``); nothing is ``eval``'d. Every key is
checked against the algorithm's constructor (including the SB3 base classes it forwards ``**kwargs`` to)
and ``policy_kwargs`` against its policy's.
"""

from __future__ import annotations

import copy
import difflib
import inspect
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from torch import nn

from sb3_cpesfa.env_records import ENV_RECORDS, find_env_record
from sb3_cpesfa.experiment.action_noise import NOISE_KEYS, build_action_noise, check_noise_keys
from sb3_cpesfa.experiment.errors import ConfigError

if TYPE_CHECKING:  # the registry imports every algorithm; the file readers need none of them
    from sb3_cpesfa.experiment.algos import AlgoSpec, EnvFacts

#: Settings of the run (not of the model) that a config may hold, with their defaults and minimums.
RUN_DEFAULTS: dict[str, int] = {"steps_per_task": 10_000, "eval_freq": 1_000, "eval_episodes": 5, "n_envs": 1}
RUN_MINIMUMS: dict[str, int] = {"steps_per_task": 1, "eval_freq": 0, "eval_episodes": 1, "n_envs": 1}
#: The run settings that change only how a run is evaluated, not how it trains.
EVALUATION_SETTINGS: tuple[str, ...] = ("eval_freq", "eval_episodes")
#: rl-zoo3 keys of a hyperparameter file that are not constructor arguments and that ``cpesfa train``
#: accepts: ``n_timesteps`` and ``callback`` are rl_zoo3's (``cpesfa train`` runs its own schedule, of
#: ``steps_per_task`` per task), ``n_envs`` is a run setting.
ZOO_ONLY_KEYS: frozenset[str] = frozenset({"n_timesteps", "callback"})
#: rl-zoo3 keys that ``cpesfa train`` does not support (``python -m sb3_cpesfa.zoo train`` does).
UNSUPPORTED_ZOO_KEYS: frozenset[str] = frozenset(
    {
        "normalize",
        "env_wrapper",
        "vec_env_wrapper",
        "frame_stack",
        "monitor_kwargs",
        "env_kwargs",
    }
)
#: Constructor parameters the runner sets itself.
RESERVED_KEYS: frozenset[str] = frozenset({"self", "env", "task", "_init_setup_model"})
#: Policy parameters the algorithm sets itself.
RESERVED_POLICY_KEYS: frozenset[str] = frozenset(
    {"self", "observation_space", "action_space", "lr_schedule", "phi_dim"}
)
#: ``policy_kwargs.activation_fn`` by name (configs are data, so classes are named, not imported).
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
}

# YAML 1.1 reads "1e-3" as a string; accept the exponent forms of YAML 1.2 as floats.
_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats (``1e-3``)."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))

#: The tag of the ``OrderedDict`` that rl-zoo3 writes its ``args.yml`` and ``config.yml`` as.
ORDERED_DICT_TAG = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[Any, Any]:
    """rl-zoo3's ``!!python/object/apply:collections.OrderedDict`` as a plain dict (its list of pairs)."""
    if isinstance(node, yaml.SequenceNode):
        args = loader.construct_sequence(node, deep=True)
    elif isinstance(node, yaml.MappingNode):
        args = loader.construct_mapping(node, deep=True).get("args", [])
    else:
        raise yaml.constructor.ConstructorError(None, None, "an OrderedDict needs its pairs", node.start_mark)
    pairs = args[0] if args else []
    try:
        return {key: value for key, value in pairs}
    except (TypeError, ValueError) as err:
        raise yaml.constructor.ConstructorError(
            None, None, f"bad OrderedDict pairs: {err}", node.start_mark
        ) from err


# Only this one tag (data: a list of pairs), nothing that would construct arbitrary Python objects.
_Loader.add_constructor(ORDERED_DICT_TAG, _ordered_dict)


def load_yaml(text: str) -> Any:
    """
    Parse YAML safely (no Python objects), with ``1e-3`` read as a float and rl-zoo3's
    ``OrderedDict`` tag read as a plain mapping.

    :param text: The YAML text.
    :return: The data.
    :raises yaml.YAMLError: for invalid YAML.
    """
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: safe


def yaml_problem(err: Exception, where: bool = True) -> str:
    """
    A YAML error in one line: what is wrong and where (PyYAML's own text spans several lines, with the
    offending line drawn under a caret).

    :param err: A ``yaml.YAMLError`` (or a ``UnicodeDecodeError`` of the file).
    :param where: Say the line and column (for a file; a ``-params`` value is parsed after spacing,
        so its columns would not be the user's).
    :return: E.g. ``"expected ',' or ']', but got '}' (line 3, column 15)"``.
    """
    if not isinstance(err, yaml.MarkedYAMLError):
        return str(err).splitlines()[0] if str(err) else type(err).__name__
    problem = err.problem or err.context or "invalid YAML"
    mark = err.problem_mark or err.context_mark
    if mark is None or not where:
        return problem
    return f"{problem} (line {mark.line + 1}, column {mark.column + 1})"


def default_config_dir() -> Path:
    """The package's ``zoo_configs/`` folder (package data: installed with the package)."""
    return Path(__file__).resolve().parents[1] / "zoo_configs"


def default_config_file(algo: AlgoSpec) -> Path:
    """
    :param algo: The algorithm.
    :return: Its hyperparameter file in the package, ``zoo_configs/<algo.name>.yml``.
    :raises ConfigError: if the package lacks it (an incomplete installation).
    """
    file = default_config_dir() / f"{algo.name}.yml"
    if not file.is_file():
        raise ConfigError(
            f"The package's hyperparameter file {file} is missing: the installation of sb3-cpesfa is "
            "incomplete (reinstall it)."
        )
    return file


def run_settings(env_id: str) -> dict[str, Any]:
    """
    The run settings of an env, from its env record.

    :param env_id: The env id.
    :return: The ``steps_per_task``, ``eval_freq``, ``eval_episodes`` its record gives (``{}`` for an
        env without a record).
    """
    record = find_env_record(env_id)
    return {} if record is None else dict(record.run_settings())


def run_setting_defaults(key: str) -> dict[str, int]:
    """
    Where a run setting comes from when a run does not give it (as an option, in ``-params`` or in its
    config entry): the env's record, else :data:`RUN_DEFAULTS`.

    :param key: One of :data:`RUN_DEFAULTS`.
    :return: The value each registered env record gives, by the env's alias (its id where it has none),
        in registration order; the envs it leaves out run with ``RUN_DEFAULTS[key]``.
    :raises KeyError: for a key that is not a run setting.
    """
    if key not in RUN_DEFAULTS:
        raise KeyError(f"{key!r} is not a run setting ({', '.join(RUN_DEFAULTS)})")
    return {
        record.alias or record.env_id: int(value)
        for record in ENV_RECORDS.values()
        if (value := record.run_settings().get(key)) is not None
    }


def read_config_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """
    Read a zoo config file: a mapping from env id to a mapping of hyperparameters.

    :param path: The YAML file.
    :return: Its content.
    :raises ConfigError: for a missing file, invalid YAML or the wrong structure.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"Config file not found: {file}")
    try:
        data = load_yaml(file.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{file} is not valid YAML: {yaml_problem(err)}.") from err
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(entry, dict) for entry in data.values()):
        raise ConfigError(f"{file} must map env ids to mappings of hyperparameters.")
    return data


def zoo_entry(
    algo: AlgoSpec, env_id: str, conf_file: str | os.PathLike[str] | None
) -> tuple[dict[str, Any], Path | None]:
    """
    The hyperparameters of an env in a zoo config: ``conf_file`` if given (the env must be in it),
    else the package's ``zoo_configs/<algo>.yml`` (an env not in it: see :func:`record_entry`).

    :param algo: The algorithm.
    :param env_id: The env id (the key in the file).
    :param conf_file: A config file given by the user (``-conf``).
    :return: The entry (``{}`` if none) and the file it came from (``None`` if none).
    :raises ConfigError: for a bad or missing file, or a ``conf_file`` without the env.
    """
    if conf_file is not None:
        data = read_config_file(conf_file)
        if env_id not in data:
            raise ConfigError(
                f"{conf_file} has no entry for {env_id}; its entries: {', '.join(map(str, data)) or 'none'}."
            )
        return copy.deepcopy(data[env_id]), Path(conf_file)
    file = default_config_file(algo)
    data = read_config_file(file)
    return (copy.deepcopy(data[env_id]), file) if env_id in data else ({}, None)


def record_entry(algo: AlgoSpec, env_id: str) -> dict[str, Any]:
    """
    The hyperparameters of an algorithm on an env that its packaged file does not name: those of the
    env's record for the algorithm (:attr:`~sb3_cpesfa.env_records.EnvRecord.hyperparams`), or none (the
    algorithm's defaults).

    :param algo: The algorithm.
    :param env_id: The env id.
    :return: The entry (``{}`` if none).
    """
    record = find_env_record(env_id)
    if record is None:
        return {}
    return copy.deepcopy({key: _plain(value) for key, value in record.hyperparams.get(algo.name, {}).items()})


def _plain(value: Any) -> Any:
    """A record's (read-only) mappings as dicts, so that an entry is plain YAML-level data."""
    if isinstance(value, Mapping):
        return {key: _plain(item) for key, item in value.items()}
    return value


def _space_flow_colons(text: str) -> str:
    """Write ``{a:1}`` as ``{a: 1}`` (YAML needs the space) inside flow collections, outside quotes."""
    out: list[str] = []
    depth, quote = 0, ""
    for i, char in enumerate(text):
        out.append(char)
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "{[":
            depth += 1
        elif char in "}]":
            depth -= 1
        elif char == ":" and depth > 0 and i + 1 < len(text) and text[i + 1] not in " \t":
            out.append(" ")
    return "".join(out)


def parse_hyperparams(items: Iterable[str]) -> dict[str, Any]:
    """
    Parse ``key:value`` overrides (rl-zoo3's ``-params``); each value is a YAML scalar or flow
    collection, e.g. ``learning_rate:1e-3``, ``policy_kwargs:{net_arch:[16],repr_dim:4}``.

    :param items: The overrides.
    :return: The hyperparameters.
    :raises ConfigError: for an item without ``key:`` or a value that is not valid YAML.
    """
    if isinstance(items, str):
        raise ConfigError(
            f"`hyperparams` is a list of key:value strings, got one string {items!r}: give [{items!r}]."
        )
    result: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition(":")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"Bad hyperparameter {item!r}: write key:value, e.g. learning_rate:0.001.")
        try:
            result[key] = load_yaml(_space_flow_colons(value.strip())) if value.strip() else None
        except yaml.YAMLError as err:
            problem = yaml_problem(err, where=False)
            raise ConfigError(f"Bad value for hyperparameter {key!r} ({value!r}): {problem}.") from err
    return result


def merge_hyperparams(base: Sequence[str], override: Sequence[str]) -> list[str]:
    """
    ``key:value`` overrides one after the other, as one list: the items of ``base`` whose key
    ``override`` does not set, then ``override``'s (what :func:`parse_hyperparams` reads from
    ``[*base, *override]``, without the items that a later one replaces).

    :param base: The earlier overrides.
    :param override: The later ones.
    :return: The merged list.
    """
    keys = {item.partition(":")[0].strip() for item in override}
    return [item for item in base if item.partition(":")[0].strip() not in keys] + list(override)


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """
    Merge two hyperparameter mappings: nested mappings merge key by key, other values are replaced.

    :param base: The lower-priority mapping.
    :param override: The higher-priority mapping.
    :return: A new merged mapping (the inputs are not changed).
    """
    merged = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def constructor_params(cls: type) -> set[str]:
    """
    The parameter names of ``cls.__init__`` and, while a constructor forwards ``**kwargs``, of its
    base classes' constructors.

    :param cls: A class.
    :return: The names (without ``*args``/``**kwargs``).
    """
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is object:
            continue
        params = inspect.signature(vars(klass)["__init__"]).parameters.values()
        names.update(p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD))
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return names


def valid_keys(algo: AlgoSpec) -> set[str]:
    """
    :param algo: The algorithm.
    :return: The keys a config of it may hold: its constructor's parameters, the run settings, the
        rl-zoo3 keys :data:`ZOO_ONLY_KEYS` and, for an algorithm that takes ``action_noise``, rl-zoo3's
        ``noise_type``/``noise_std`` (:mod:`~sb3_cpesfa.experiment.action_noise`) instead of it.
    """
    params = constructor_params(algo.algo_class) - RESERVED_KEYS
    if "action_noise" in params:
        params = (params - {"action_noise"}) | NOISE_KEYS
    return params | set(RUN_DEFAULTS) | ZOO_ONLY_KEYS


def _unknown_key(key: str, valid: Iterable[str], where: str) -> ConfigError:
    valid = sorted(valid)
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return ConfigError(f"Unknown hyperparameter {key!r} in {where}.{hint} Valid keys: {', '.join(valid)}.")


def validate_hyperparams(algo: AlgoSpec, hyperparams: Mapping[str, Any], where: str) -> None:
    """
    Check the keys of a hyperparameter mapping (and of its ``policy_kwargs``) and the run settings.

    :param algo: The algorithm.
    :param hyperparams: YAML-level hyperparameters.
    :param where: Where they come from, for messages (e.g. a file name or ``"`hyperparams`"``).
    :raises ConfigError: for an unknown key, a reserved key or a bad run setting.
    """
    valid = valid_keys(algo)
    for key in hyperparams:
        if key in RESERVED_KEYS:
            raise ConfigError(
                f"{key!r} in {where} is set by the runner (from `env` and `tasks`), not a config."
            )
        if key == "action_noise":
            raise ConfigError(
                f"action_noise in {where} is an object, not a config value; set noise_type "
                "(normal or ornstein-uhlenbeck) and noise_std instead, as rl-zoo3 does."
            )
        if key in UNSUPPORTED_ZOO_KEYS:
            raise ConfigError(
                f"{key!r} in {where} is an rl-zoo3 setting that `cpesfa train` does not support; train with "
                "rl_zoo3 instead (python -m sb3_cpesfa.zoo train, see the README)."
            )
        if key not in valid:
            raise _unknown_key(key, valid, where)
    policy_kwargs = hyperparams.get("policy_kwargs")
    if policy_kwargs is not None:
        if not isinstance(policy_kwargs, Mapping):
            raise ConfigError(f"policy_kwargs in {where} must be a mapping, got {policy_kwargs!r}.")
        valid_policy = constructor_params(algo.policy_class) - RESERVED_POLICY_KEYS
        for key in policy_kwargs:
            if key not in valid_policy:
                raise _unknown_key(
                    f"policy_kwargs.{key}", {f"policy_kwargs.{k}" for k in valid_policy}, where
                )
        activation = policy_kwargs.get("activation_fn")
        if activation is not None and (
            not isinstance(activation, str) or activation.lower() not in ACTIVATIONS
        ):
            raise ConfigError(
                f"policy_kwargs.activation_fn in {where} must name one of {', '.join(ACTIVATIONS)}; "
                f"got {activation!r}."
            )
    for key, minimum in RUN_MINIMUMS.items():
        value = hyperparams.get(key, minimum)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r} (in {where}).")


def _check_fixed(
    algo: AlgoSpec, hyperparams: Mapping[str, Any], fixed: Mapping[str, Any], path: str = ""
) -> None:
    for key, value in fixed.items():
        if key not in hyperparams:
            continue
        given = hyperparams[key]
        if isinstance(value, Mapping) and isinstance(given, Mapping):
            _check_fixed(algo, given, value, f"{path}{key}.")
        elif given != value:
            raise ConfigError(
                f"{algo.name} fixes {path}{key} to {value!r} (that is what makes it {algo.name}); "
                f"the config sets {given!r}."
            )


@dataclass(frozen=True)
class ResolvedConfig:
    """
    The hyperparameters of a run after merging and checking.

    :param hyperparams: YAML-level hyperparameters, run settings included (what ``config.yml`` holds).
    :param source: The zoo config file the env's entry came from (``None``: none).
    :param from_record: Whether the env's entry came from its env record (:func:`record_entry`).
    :param given: The keys that the algorithm's defaults, the env's entry or the overrides give (not
        those that only the run defaults or the env's run settings do).
    """

    hyperparams: dict[str, Any]
    source: Path | None
    from_record: bool = False
    given: frozenset[str] = frozenset()

    @property
    def defaults_only(self) -> bool:
        """Whether no entry gave hyperparameters for the env: the algorithm trains with its defaults."""
        return self.source is None and not self.from_record

    def run_setting(self, key: str) -> int:
        """
        :param key: One of :data:`RUN_DEFAULTS`.
        :return: Its value.
        """
        return int(self.hyperparams.get(key, RUN_DEFAULTS[key]))


def resolve_config(
    algo: AlgoSpec,
    env_id: str,
    conf_file: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | Sequence[str] = (),
) -> ResolvedConfig:
    """
    Merge (lowest first) the run defaults, the env's run settings (its env record), the algorithm's
    defaults, the zoo config entry of the env (or, for an env the packaged file does not name, its
    record's entry, :func:`record_entry`) and the overrides; check every key; apply the algorithm's
    fixed hyperparameters. rl_zoo3's ``n_timesteps`` and ``callback`` are dropped: ``cpesfa train``
    runs ``steps_per_task`` steps per task with its own schedule.

    :param algo: The algorithm.
    :param env_id: The env id.
    :param conf_file: A config file to use instead of ``zoo_configs/<algo>.yml``.
    :param overrides: ``key:value`` strings (``-params``) or a mapping.
    :return: The resolved config.
    :raises ConfigError: for any invalid input.
    """
    entry, source = zoo_entry(algo, env_id, conf_file)
    from_record = False
    if conf_file is None and source is None:
        entry = record_entry(algo, env_id)
        from_record = bool(entry)
    validate_hyperparams(algo, entry, f"the env record of {env_id}" if from_record else str(source))
    extra = parse_hyperparams(overrides) if not isinstance(overrides, Mapping) else dict(overrides)
    validate_hyperparams(algo, extra, "`hyperparams`")
    base = deep_merge(RUN_DEFAULTS, run_settings(env_id))
    merged = deep_merge(deep_merge(deep_merge(base, algo.defaults), entry), extra)
    for key in ZOO_ONLY_KEYS:
        merged.pop(key, None)
    _check_fixed(algo, merged, algo.fixed)
    merged = deep_merge(merged, algo.fixed)
    validate_hyperparams(algo, merged, "the merged config")
    check_noise_keys(merged, "the merged config")
    return ResolvedConfig(merged, source, from_record, frozenset(algo.defaults) | set(entry) | set(extra))


#: Constructor arguments that a run sets from its options (``args.yml`` records them), which
#: :func:`recorded_hyperparams` does not fill in.
RUN_OPTION_KEYS: frozenset[str] = frozenset({"seed", "device", "verbose", "tensorboard_log"})


def recorded_hyperparams(algo: AlgoSpec, hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """
    What a run's ``config.yml`` records: every hyperparameter the run trains with. The resolved
    config's own values (run settings included) come first, then each other constructor argument that a
    config may set, at the constructor's default
    (:meth:`~sb3_cpesfa.experiment.algos.AlgoSpec.constructor_defaults`), so that the file states the
    run in full whatever env it is (an own env or an MO-Gymnasium env has no entry in the package's
    files) and a run reads the same after a default changes. Left out: arguments
    whose default is ``None`` (the algorithm's own choice; rl-zoo3's ``enjoy`` reads a ``null``
    ``replay_buffer_class`` as a name) or not plain YAML (a class), those the options set
    (:data:`RUN_OPTION_KEYS`) and ``action_noise`` (a config gives ``noise_type``/``noise_std``).

    :param algo: The algorithm.
    :param hyperparams: The resolved config (:attr:`ResolvedConfig.hyperparams`).
    :return: The record.
    """
    settable = valid_keys(algo) - RUN_OPTION_KEYS
    defaults = {
        key: value
        for key, value in sorted(algo.constructor_defaults().items())
        if key in settable and key not in hyperparams and value is not None
    }
    return {**copy.deepcopy(dict(hyperparams)), **defaults}


def model_kwargs(algo: AlgoSpec, config: ResolvedConfig, env: EnvFacts) -> dict[str, Any]:
    """
    The constructor kwargs of the algorithm from a resolved config: run settings removed, named
    activations turned into classes, ``train_freq`` lists into tuples, ``noise_type``/``noise_std`` into
    ``action_noise``.

    :param algo: The algorithm.
    :param config: The resolved config.
    :param env: Facts of the env.
    :return: Keyword arguments for ``algo.algo_class(policy, env, **kwargs)``.
    :raises ConfigError: if noise is set for an env whose actions are not continuous.
    """
    kwargs = {
        key: copy.deepcopy(value)
        for key, value in config.hyperparams.items()
        if key not in RUN_DEFAULTS and key not in NOISE_KEYS
    }
    if config.hyperparams.get("noise_type") is not None:
        kwargs["action_noise"] = build_action_noise(
            config.hyperparams["noise_type"], config.hyperparams["noise_std"], env.action_space
        )
    kwargs.setdefault("policy", algo.policy)
    policy_kwargs = kwargs.get("policy_kwargs")
    if isinstance(policy_kwargs, dict) and isinstance(policy_kwargs.get("activation_fn"), str):
        policy_kwargs["activation_fn"] = ACTIVATIONS[policy_kwargs["activation_fn"].lower()]
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs
