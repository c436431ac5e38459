"""The experiment layer behind the CLI: registry, envs, configs, task lists, run folders, saved models."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_cpesfa import CPeSFASAC, PhiReplayBuffer, SACRelabel
from sb3_cpesfa.experiment import (
    ALGOS,
    ConfigError,
    TrainOptions,
    get_algo,
    prepare,
    resolve_config,
    resolve_env,
)
from sb3_cpesfa.experiment.algos import algo_of_saved_model, check_action_space
from sb3_cpesfa.experiment.config import (
    deep_merge,
    default_config_dir,
    parse_hyperparams,
    read_config_file,
    run_settings,
    valid_keys,
)
from sb3_cpesfa.experiment.env_specs import ENV_ALIASES, env_name, mo_gymnasium_available
from sb3_cpesfa.experiment.evaluate import value_estimate
from sb3_cpesfa.experiment.folders import create_run_folder, find_args_file, find_run_folders, read_run_args
from sb3_cpesfa.experiment.saved_models import read_saved_model
from sb3_cpesfa.experiment.schedule import parse_weights, resolve_tasks
from sb3_cpesfa.tasks import task_table

CONTINUOUS_ALGOS = ("cpesfa_sac", "sf_sac", "sac", "sac_relabel")
TINY = ["policy_kwargs:{net_arch:[16]}", "buffer_size:1000"]

# --- algorithms ---------------------------------------------------------------------------------


def test_registry_names_classes_and_action_spaces() -> None:
    assert set(CONTINUOUS_ALGOS) <= set(ALGOS)
    assert get_algo("cpesfa_sac").algo_class is CPeSFASAC
    assert get_algo("sf_sac").algo_class is CPeSFASAC
    assert get_algo("sac").algo_class is SAC and get_algo("sac_relabel").algo_class is SACRelabel
    for name in CONTINUOUS_ALGOS:
        assert get_algo(name).supports(spaces.Box(-1, 1, (2,)))
        assert not get_algo(name).supports(spaces.Discrete(4))


def test_the_registry_reads_action_spaces_from_the_classes_that_check_them() -> None:
    from sb3_cpesfa.experiment.algos import AlgoSpec

    for spec in ALGOS.values():
        checked = getattr(spec.algo_class, "action_space_types", None)
        assert checked is None or spec.action_spaces == checked  # one statement of the fact
    with pytest.raises(TypeError, match="SAC checks no action space itself"):
        AlgoSpec(name="x", algo_class=SAC, summary="SB3's SAC, with no action_spaces given")


def test_unknown_algorithm_suggests_the_closest() -> None:
    with pytest.raises(ConfigError, match="Did you mean 'cpesfa_sac'"):
        get_algo("cpesfa-sak")


def test_unsupported_action_space_names_the_algorithms_that_can() -> None:
    with pytest.raises(ConfigError, match="does not support the Discrete action space") as info:
        check_action_space(get_algo("sac"), "cpesfa/GridWorld-v0", spaces.Discrete(4))
    discrete = [name for name, spec in ALGOS.items() if spec.supports(spaces.Discrete(4))]
    for name in discrete:
        assert name in str(info.value)


@pytest.mark.parametrize("algo", CONTINUOUS_ALGOS)
def test_prepare_builds_each_algorithm_and_writes_nothing(algo: str, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    exp = prepare(TrainOptions(algo=algo, tasks="1-2", seed=0, log_folder=logs, hyperparams=TINY))
    model = exp.model
    assert isinstance(model, get_algo(algo).algo_class)
    # Table 2's gamma; SB3's lr and batch on Reacher (the paper's collapse in long runs)
    assert model.gamma == 0.95 and model.learning_rate == 3e-4 and model.batch_size == 256
    if algo in ("cpesfa_sac", "sf_sac"):
        assert isinstance(model, CPeSFASAC)
        assert model.policy.repr_dim == (0 if algo == "sf_sac" else 16)
    elif algo == "sac_relabel":
        assert isinstance(model.replay_buffer, PhiReplayBuffer) and model.replay_buffer.phi_dim == 4
    else:
        assert type(model.replay_buffer) is ReplayBuffer
    assert not logs.exists()


def _failing_setup(error: Exception) -> Callable[[object], None]:
    def setup_model(self: object) -> None:
        raise error

    return setup_model


@pytest.mark.parametrize(
    "error", [TypeError("a value of the wrong type"), ValueError("a value out of range")]
)
def test_a_value_the_constructor_refuses_is_bad_input(
    error: Exception, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The constructor's TypeError or ValueError is a hyperparameter it refused: a ConfigError."""
    monkeypatch.setattr(get_algo("sac").algo_class, "_setup_model", _failing_setup(error))
    options = TrainOptions(algo="sac", tasks="1", seed=0, log_folder=tmp_path / "logs", hyperparams=TINY)
    with pytest.raises(ConfigError, match=f"Cannot build sac with these hyperparameters: {error}"):
        prepare(options)


def test_another_error_in_the_constructor_is_a_bug_not_bad_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An AttributeError while the model is built is raised as it is, not reported as bad
    hyperparameters; through the CLI it is an exception with exit status 1, not an ``Error:`` line."""
    from sb3_cpesfa_cli.main import app
    from typer.testing import CliRunner

    bug = AttributeError("'NoneType' object has no attribute 'shape'")
    monkeypatch.setattr(get_algo("sac").algo_class, "_setup_model", _failing_setup(bug))
    options = TrainOptions(algo="sac", tasks="1", seed=0, log_folder=tmp_path / "logs", hyperparams=TINY)
    with pytest.raises(AttributeError, match="no attribute 'shape'") as raised:
        prepare(options)
    assert not isinstance(raised.value, ConfigError)
    args = ["train", "--algo", "sac", "--tasks", "1", "-f", str(tmp_path / "logs"), "-params", *TINY]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1, result.output
    assert result.exception is bug
    assert "Cannot build" not in result.output and "Error:" not in result.output
    assert not (tmp_path / "logs").exists()


def test_saved_models_are_recognised(tmp_path: Path) -> None:
    for algo in CONTINUOUS_ALGOS:
        exp = prepare(TrainOptions(algo=algo, tasks="1", seed=0, log_folder=tmp_path, hyperparams=TINY))
        path = tmp_path / f"{algo}.zip"
        exp.model.save(path)
        assert algo_of_saved_model(read_saved_model(path)).name == algo


def _rewrite_data(path: Path, target: Path, change: Callable[[dict[str, Any]], None]) -> Path:
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    change(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, raw in entries.items():
            archive.writestr(name, raw)
    return target


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac", "sf_sac_gpi"])
def test_the_saved_algorithm_class_tells_the_algorithm(algo: str, tmp_path: Path) -> None:
    """The package's zips record their class: that name is read, the policy class's text is not."""
    exp = prepare(TrainOptions(algo=algo, tasks="1", seed=0, log_folder=tmp_path, hyperparams=TINY))
    exp.model.save(tmp_path / "model.zip")
    saved = read_saved_model(tmp_path / "model.zip")
    assert saved.algorithm_class == f"{type(exp.model).__module__}.{type(exp.model).__name__}"
    assert saved.policy_name is None  # not sniffed
    assert algo_of_saved_model(saved).name == algo

    def no_method_text(data: dict[str, Any]) -> None:
        data["policy_class"] = {"__module__": data["policy_class"]["__module__"]}

    bare = _rewrite_data(tmp_path / "model.zip", tmp_path / "bare.zip", no_method_text)
    assert algo_of_saved_model(read_saved_model(bare)).name == algo

    def other_class(data: dict[str, Any]) -> None:
        data["algorithm_class"] = "somewhere.Else"

    other = _rewrite_data(tmp_path / "model.zip", tmp_path / "other.zip", other_class)
    with pytest.raises(ConfigError, match=r"its algorithm class is somewhere\.Else"):
        algo_of_saved_model(read_saved_model(other))


# sf_sac_gpi came with the recorded class: no zip of it lacks one (without, it would read as sf_sac).
@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac", "cpesfa_discrete", "sfdqn", "pesfa"])
def test_old_zips_without_the_algorithm_class_are_told_by_their_policy_class(
    algo: str, tmp_path: Path
) -> None:
    """Zips saved before the class was recorded: told by the policy class, its name sniffed."""
    env = "reacher" if algo.startswith(("cpesfa_sac", "sf_")) else "grid-world"
    options = TrainOptions(
        algo=algo, env=env, tasks="1", seed=0, log_folder=tmp_path, hyperparams=["buffer_size:100"]
    )
    exp = prepare(options)
    exp.model.save(tmp_path / "model.zip")
    old = _rewrite_data(
        tmp_path / "model.zip", tmp_path / "old.zip", lambda data: data.pop("algorithm_class")
    )
    saved = read_saved_model(old)
    assert saved.algorithm_class is None and saved.policy_name == exp.algo.policy_class.__name__
    assert algo_of_saved_model(saved).name == algo


# --- envs and tasks -----------------------------------------------------------------------------


@pytest.mark.parametrize(("alias", "env_id"), list(ENV_ALIASES.items()))
def test_aliases_resolve_to_the_package_envs(alias: str, env_id: str) -> None:
    spec = resolve_env(alias)
    assert spec.env_id == env_id and spec.family is not None
    assert resolve_env(env_id) == spec


def test_env_name_is_rl_zoo3s() -> None:
    assert env_name("cpesfa/Reacher-v0") == "cpesfa-Reacher-v0"
    assert resolve_env("reacher").name == "cpesfa-Reacher-v0"


def test_unknown_or_non_sf_env_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="Did you mean 'reacher'"):
        resolve_env("reachr")
    with pytest.raises(ConfigError, match="not a successor-feature task env"):
        resolve_env("CartPole-v1")


def _needs_box2d(**kwargs: Any) -> Any:
    import gymnasium as gym

    raise gym.error.DependencyNotInstalled("Box2D is not installed, pip install 'gymnasium[box2d]'")


def test_an_env_whose_dependency_is_missing_is_one_config_error(tmp_path: Path) -> None:
    """An env that needs a package not installed here (a lunar lander without Box2D) is a ConfigError
    naming the env and Gymnasium's advice; the CLI prints it and exits 2, no traceback."""
    import gymnasium as gym
    from sb3_cpesfa_cli.main import app
    from typer.testing import CliRunner

    if "NeedsBox2D-v0" not in gym.registry:
        gym.register("NeedsBox2D-v0", entry_point=_needs_box2d)
    with pytest.raises(ConfigError, match=r"NeedsBox2D-v0 cannot be built here: Box2D is not installed"):
        resolve_env("NeedsBox2D-v0").make()
    result = CliRunner().invoke(app, ["train", "--env", "NeedsBox2D-v0", "-f", str(tmp_path / "logs")])
    assert result.exit_code == 2, result.output
    assert "cannot be built here: Box2D is not installed" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "logs").exists()


@pytest.mark.skipif(not mo_gymnasium_available(), reason="needs the mo extra")
def test_mo_env_takes_w_but_not_tasks() -> None:
    spec = resolve_env("mo-reacher-v5")
    assert spec.multi_objective and spec.family is None
    tasks = resolve_tasks(spec, 4, w="0.25,0.25,0.25,0.25")
    np.testing.assert_array_equal(tasks.weights, [[0.25] * 4])
    with pytest.raises(ConfigError, match="has no task table"):
        resolve_tasks(spec, 4, tasks="1-2")
    with pytest.raises(ConfigError, match="has no task table"):
        resolve_tasks(spec, 4)


def test_task_lists() -> None:
    reacher = resolve_env("reacher")
    everything = resolve_tasks(reacher, 4)
    assert everything.ids == tuple(range(1, 10))
    np.testing.assert_array_equal(everything.weights, task_table("reacher"))
    some = resolve_tasks(reacher, 4, tasks="2,4-5")
    assert some.ids == (2, 4, 5) and some.describe(0) == "task 2 w=[0, 1, 0, 0]"
    literal = resolve_tasks(reacher, 4, w="[1, 0, -0.5, 0]")
    assert literal.ids == (None,) and literal.weights.tolist() == [[1, 0, -0.5, 0]]
    for bad in ("1-12", "3-1", "x"):
        with pytest.raises(ConfigError, match="Bad `tasks`"):
            resolve_tasks(reacher, 4, tasks=bad)
    with pytest.raises(ConfigError, match="not both"):
        resolve_tasks(reacher, 4, tasks="1", w="1,0,0,0")


@pytest.mark.parametrize("bad", ["1,0,0", "a,b,c,d", "1,0,0,nan", ""])
def test_bad_weights(bad: str) -> None:
    with pytest.raises(ConfigError, match="`w` must be 4"):
        parse_weights(bad, 4)


# --- configs ------------------------------------------------------------------------------------


def test_hyperparams_are_yaml_values() -> None:
    parsed = parse_hyperparams(
        [
            "learning_rate:1e-3",
            "policy_kwargs:{net_arch:[16],repr_dim:4}",
            "ent_coef:auto_0.1",
            "train_freq:[1, episode]",
        ]
    )
    assert parsed == {
        "learning_rate": 0.001,
        "policy_kwargs": {"net_arch": [16], "repr_dim": 4},
        "ent_coef": "auto_0.1",
        "train_freq": [1, "episode"],
    }
    nested = parse_hyperparams(["policy_kwargs:{net_arch: {pi: [8], qf: [8]}}"])["policy_kwargs"]
    assert nested == {"net_arch": {"pi": [8], "qf": [8]}}
    for bad in ("learning_rate", ":1", "a:{b"):
        with pytest.raises(ConfigError):
            parse_hyperparams([bad])


def test_deep_merge_merges_mappings_and_replaces_the_rest() -> None:
    base = {"a": 1, "policy_kwargs": {"net_arch": {"pi": [64], "qf": [256]}, "repr_dim": 16}}
    merged = deep_merge(base, {"policy_kwargs": {"net_arch": [16]}})
    assert merged == {"a": 1, "policy_kwargs": {"net_arch": [16], "repr_dim": 16}}
    assert base["policy_kwargs"]["net_arch"] == {"pi": [64], "qf": [256]}


def test_the_continuous_zoo_configs_name_reacher_and_point_maze_in_rl_zoo_format() -> None:
    """Each continuous algorithm's file has an entry for both continuous envs, in rl-zoo3's format; the
    values they train with are pinned in test_shipped_hyperparameters.py."""
    folder = default_config_dir()
    assert folder is not None
    for algo in CONTINUOUS_ALGOS:
        data = read_config_file(folder / f"{algo}.yml")
        assert set(data) == {"cpesfa/Reacher-v0", "cpesfa/PointMaze-v0"}
        for env_id in data:
            config = resolve_config(get_algo(algo), env_id).hyperparams
            # rl-zoo3's format: n_timesteps and policy, no run settings (rl_zoo3 would pass them on)
            assert not {"steps_per_task", "eval_freq", "eval_episodes"} & set(data[env_id])
            assert data[env_id]["policy"] == "MlpPolicy"
            assert config["steps_per_task"] == run_settings(env_id)["steps_per_task"]
            assert "n_timesteps" not in config and "callback" not in config
            env = resolve_env(env_id).make()
            assert isinstance(env.action_space, spaces.Box)  # continuous algorithms, continuous envs
            env.close()


def test_overrides_beat_the_zoo_config() -> None:
    config = resolve_config(
        get_algo("cpesfa_sac"), "cpesfa/Reacher-v0", overrides=["gamma:0.5", "steps_per_task:7"]
    )
    assert config.hyperparams["gamma"] == 0.5 and config.run_setting("steps_per_task") == 7
    assert config.hyperparams["target_entropy"] == 0  # the file's other values stay


def test_env_without_entry_gets_the_algorithm_defaults() -> None:
    config = resolve_config(get_algo("sac"), "mo-hopper-v5")
    assert config.source is None
    assert "learning_rate" not in config.hyperparams  # SB3's SAC default, as CPeSFASAC's
    assert config.hyperparams["policy_kwargs"]["net_arch"] == {"pi": [64, 64], "qf": [256, 256]}
    assert config.run_setting("steps_per_task") == 10_000


def test_unknown_and_reserved_keys(tmp_path: Path) -> None:
    algo = get_algo("cpesfa_sac")
    assert {"learning_rate", "sf_loss", "buffer_size", "steps_per_task"} <= valid_keys(algo)
    with pytest.raises(ConfigError, match=r"'lerning_rate'.*Did you mean 'learning_rate'.*Valid keys"):
        resolve_config(algo, "cpesfa/Reacher-v0", overrides=["lerning_rate:0.1"])
    with pytest.raises(ConfigError, match=r"policy_kwargs\.foo"):
        resolve_config(algo, "cpesfa/Reacher-v0", overrides=["policy_kwargs:{foo:1}"])
    with pytest.raises(ConfigError, match="set by the runner"):
        resolve_config(algo, "cpesfa/Reacher-v0", overrides=["task:[1,0,0,0]"])
    with pytest.raises(ConfigError, match="sf_loss"):  # only CPeSFASAC has it
        resolve_config(get_algo("sac"), "cpesfa/Reacher-v0", overrides=["sf_loss:vector"])
    with pytest.raises(ConfigError, match=r"fixes policy_kwargs\.repr_dim"):
        resolve_config(get_algo("sf_sac"), "cpesfa/Reacher-v0", overrides=["policy_kwargs:{repr_dim:8}"])
    bad = tmp_path / "bad.yml"
    bad.write_text("cpesfa/Reacher-v0:\n  gama: 0.9\n")
    with pytest.raises(ConfigError, match=r"'gama'.*bad\.yml"):
        resolve_config(algo, "cpesfa/Reacher-v0", conf_file=bad)
    with pytest.raises(ConfigError, match="no entry for cpesfa/PointMaze-v0"):
        resolve_config(algo, "cpesfa/PointMaze-v0", conf_file=bad)
    with pytest.raises(ConfigError, match="steps_per_task must be an integer >= 1"):
        resolve_config(algo, "cpesfa/Reacher-v0", overrides=["steps_per_task:0"])


# --- run folders and saved models ---------------------------------------------------------------


def test_run_folders_increment_and_are_never_reused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    first = create_run_folder(tmp_path, "sac", "cpesfa-Reacher-v0")
    second = create_run_folder(tmp_path, "sac", "cpesfa-Reacher-v0")
    assert (first.name, second.name) == ("cpesfa-Reacher-v0_1", "cpesfa-Reacher-v0_2")
    # Another process may create the next folder between the scan and makedirs: the loop skips it.
    monkeypatch.setattr("sb3_cpesfa.experiment.folders.latest_run_id", lambda *_: 0)
    assert create_run_folder(tmp_path, "sac", "cpesfa-Reacher-v0").name == "cpesfa-Reacher-v0_3"


def test_args_files(tmp_path: Path) -> None:
    run = tmp_path / "sac" / "cpesfa-Reacher-v0_1"
    (run / "cpesfa-Reacher-v0").mkdir(parents=True)
    args = run / "cpesfa-Reacher-v0" / "args.yml"
    record = {
        "algo": "sac",
        "env": "cpesfa/Reacher-v0",
        "tasks": [1, None],
        "task_weights": [[1, 0, 0, 0]] * 2,
    }
    args.write_text(yaml.safe_dump({**record, "steps_per_task": 100, "seed": 3}))
    model = run / "cpesfa-Reacher-v0.zip"
    assert find_args_file(model) == args
    read = read_run_args(args)
    assert read.task_ids == (1, None) and read.run_folder == run and read.seed == 3
    assert (
        find_run_folders([tmp_path])
        == [run]
        == find_run_folders([tmp_path / "sac"])
        == find_run_folders([run])
    )
    args.write_text(yaml.safe_dump(record))
    with pytest.raises(ConfigError, match="lacks steps_per_task"):
        read_run_args(args)
    with pytest.raises(ConfigError, match="not a run folder"):
        find_run_folders([tmp_path / "sac" / "cpesfa-Reacher-v0_1" / "cpesfa-Reacher-v0"])


def test_bad_model_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        read_saved_model(tmp_path / "missing.zip")
    text = tmp_path / "text.zip"
    text.write_text("not a zip")
    with pytest.raises(ConfigError, match="not a zip file"):
        read_saved_model(text)
    import zipfile

    with zipfile.ZipFile(tmp_path / "empty.zip", "w") as archive:
        archive.writestr("other", "x")
    with pytest.raises(ConfigError, match="no 'data' entry"):
        read_saved_model(tmp_path / "empty.zip")
    with zipfile.ZipFile(tmp_path / "corrupt.zip", "w") as archive:
        archive.writestr("data", "{not json")
    with pytest.raises(ConfigError, match="corrupt"):
        read_saved_model(tmp_path / "corrupt.zip")


# --- value estimates ----------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sac"])
def test_value_estimate_is_the_min_over_critic_heads(algo: str, tmp_path: Path) -> None:
    model = prepare(TrainOptions(algo=algo, tasks="1", seed=0, log_folder=tmp_path, hyperparams=TINY)).model
    obs = model.observation_space.sample()
    action = np.array([0.5, -0.25], dtype=np.float32)
    w = np.array([0.0, 1.0, 0.0, 0.0])
    if isinstance(model, CPeSFASAC):
        expected = model.q_values(obs[None], action[None], w=w).min()
    else:
        obs_tensor, _ = model.policy.obs_to_tensor(obs)
        with th.no_grad():
            heads = model.critic(obs_tensor, th.as_tensor(action[None]))  # Reacher's actions are in [-1, 1]
        expected = min(float(q) for q in heads)
    assert value_estimate(model, obs, action, w) == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac", "sf_sac_gpi", "sac", "sac_relabel"])
def test_reacher_ships_the_stable_learning_rate_and_batch_to_every_continuous_algorithm(
    algo: str, tmp_path: Path
) -> None:
    """The late-collapse fix: SB3's lr 3e-4 and batch 256 on Reacher, not the paper's lr 1e-3 and
    batch 128 (those collapse in long runs); the model and its optimizers get them."""
    options = TrainOptions(algo=algo, env="reacher", tasks="1", steps_per_task=100, log_folder=tmp_path)
    for hyperparams, lr, batch in ([], 3e-4, 256), (["learning_rate:0.001", "batch_size:128"], 1e-3, 128):
        exp = prepare(replace(options, hyperparams=hyperparams))  # the paper's values: one option away
        try:
            model = exp.model
            assert (model.learning_rate, model.batch_size) == (lr, batch)
            optimizers = [model.actor.optimizer, model.critic.optimizer]
            assert all(group["lr"] == lr for opt in optimizers for group in opt.param_groups)
        finally:
            exp.train_env.close()
            exp.eval_env.close()


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac", "sf_sac_gpi", "sac", "sac_relabel"])
def test_reacher_ships_the_higher_entropy_target_and_the_sac_baselines_three_heads(
    algo: str, tmp_path: Path
) -> None:
    """The late-collapse fix of the entropy target: 0 on Reacher, not SB3's -dim(A) = -2, for every
    continuous algorithm; the SAC baselines (no clip of their targets) take the minimum over three Q
    heads. The model gets the target as a float; the critic and its target both have the heads."""
    options = TrainOptions(algo=algo, env="reacher", tasks="1", steps_per_task=100, log_folder=tmp_path)
    heads = 3 if algo in ("sac", "sac_relabel") else 2
    for hyperparams, target, n_critics in (
        ([], 0.0, heads),
        (["target_entropy:auto", "policy_kwargs:{n_critics:2}"], -2.0, 2),  # SB3's: one option away
    ):
        exp = prepare(replace(options, hyperparams=hyperparams))
        try:
            model = exp.model
            assert model.target_entropy == target and isinstance(model.target_entropy, float)
            assert model.policy.critic.n_critics == model.policy.critic_target.n_critics == n_critics
        finally:
            exp.train_env.close()
            exp.eval_env.close()


def test_an_env_its_algorithms_file_does_not_name_trains_with_the_algorithms_defaults(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A missing hyperparameter file is an incomplete installation; an env that the algorithm's file
    does not name (the package's own envs included) gets the algorithm's defaults, said by the CLI."""
    from sb3_cpesfa_cli.main import app
    from typer.testing import CliRunner

    import sb3_cpesfa.experiment.config as config_module
    from sb3_cpesfa.experiment.run import TrainOptions, prepare

    folder = tmp_path / "zoo_configs"
    folder.mkdir()
    monkeypatch.setattr(config_module, "default_config_dir", lambda: folder)
    options = TrainOptions(env="reacher", tasks="1", steps_per_task=10, log_folder=tmp_path / "logs")
    with pytest.raises(ConfigError, match=r"cpesfa_sac\.yml is missing: the installation .* is incomplete"):
        prepare(options)
    (folder / "cpesfa_sac.yml").write_text("cpesfa/PointMaze-v0:\n  gamma: 0.9\n")
    exp = prepare(options)
    try:
        assert exp.config.source is None and exp.config.defaults_only
        defaults = get_algo("cpesfa_sac").constructor_defaults()
        assert exp.model.gamma == defaults["gamma"] and exp.model.learning_rate == defaults["learning_rate"]
        assert exp.config.run_setting("eval_episodes") == 5  # the record's run settings still apply
    finally:
        exp.train_env.close()
        exp.eval_env.close()
    assert not (tmp_path / "logs").exists()
    tiny = ["learning_starts:5", "batch_size:4", "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"]
    result = CliRunner().invoke(
        app,
        ["train", "--env", "reacher", "--tasks", "1", "--steps-per-task", "10", "--eval-freq", "0",
         "--eval-episodes", "1", "--no-progress", "-f", str(tmp_path / "logs"), "-params", *tiny],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "No cpesfa_sac config for cpesfa/Reacher-v0: using the algorithm's defaults." in result.stderr


def test_rl_zoo_files_work_with_cpesfa_train(tmp_path: Path) -> None:
    """rl-zoo3's n_timesteps/policy/callback are accepted (and not passed on); its preprocessing keys
    are a clear error; hyphenated names are the rl-zoo names."""
    algo = get_algo("cpesfa-sac")
    assert algo is get_algo("cpesfa_sac") is get_algo("CPeSFA-SAC")
    assert get_algo("SAC") is get_algo("sac")
    with pytest.raises(ConfigError, match=r"Unknown algorithm 'SAC_X'\. Did you mean 'sac'"):
        get_algo("SAC_X")
    conf = tmp_path / "zoo.yml"
    conf.write_text(
        "cpesfa/Reacher-v0:\n  n_timesteps: 900\n  policy: MlpPolicy\n"
        "  callback: sb3_cpesfa.zoo.TaskSchedule\n  gamma: 0.9\n"
    )
    config = resolve_config(algo, "cpesfa/Reacher-v0", conf_file=conf)
    assert config.hyperparams["gamma"] == 0.9 and config.run_setting("steps_per_task") == 5000
    assert not {"n_timesteps", "callback"} & set(config.hyperparams)
    conf.write_text("cpesfa/Reacher-v0:\n  normalize: true\n")
    with pytest.raises(ConfigError, match=r"'normalize'.*rl-zoo3 setting.*sb3_cpesfa\.zoo"):
        resolve_config(algo, "cpesfa/Reacher-v0", conf_file=conf)
