"""The policy library, its values through χ, GPI, library training and the per-policy-critic peer."""

from __future__ import annotations

import copy
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_cpesfa_cli.main import app
from stable_baselines3.common.evaluation import evaluate_policy
from toy_envs import LineEnv
from typer.testing import CliRunner

from sb3_cpesfa import SFGPISAC, CPeSFADiscreteSAC, CPeSFASAC, TaskScheduleCallback
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.gradient_step import Steps
from sb3_cpesfa.common.soft_sf import critic_loss

TINY = {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}
TASKS = [[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]
REACHER_TASKS = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]


def tiny(cls: type = CPeSFASAC, env: Any = None, **kwargs: Any) -> Any:
    kwargs.setdefault("policy_kwargs", {"net_arch": [16]} if cls is SFGPISAC else TINY)
    kwargs.setdefault("learning_starts", 20)
    kwargs.setdefault("batch_size", 16)
    kwargs.setdefault("seed", 0)
    return cls("MlpPolicy", env if env is not None else LineEnv(), **kwargs)


def trained(cls: type = CPeSFASAC, n_tasks: int = 2, steps: int = 40, **kwargs: Any) -> Any:
    model = tiny(cls, **kwargs)
    tasks = TASKS if model.phi_dim == 2 else REACHER_TASKS
    schedule = TaskScheduleCallback(tasks[:n_tasks], steps_per_task=steps)
    model.learn(schedule.total_timesteps, callback=schedule)
    return model


def sample_obs(model: Any, n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(0)
    low, high = model.observation_space.low, model.observation_space.high
    return rng.uniform(np.maximum(low, -1), np.minimum(high, 1), size=(n, *low.shape)).astype(np.float32)


def sample_actions(model: Any, n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(1)
    space = model.action_space
    return rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(np.float32)


# --- the library -------------------------------------------------------------------------------------


def test_schedule_snapshots_each_task_end_with_its_weights() -> None:
    model = trained(n_tasks=3)
    library = model.policy_library
    assert [p.timestep for p in library] == [40, 80, 120]
    np.testing.assert_array_equal(np.stack([p.task for p in library]), TASKS)
    # Actor parameters only: exactly the actor's state_dict, no optimizer state.
    assert set(library[-1].actor) == set(model.actor.state_dict())
    for name, value in model.actor.state_dict().items():
        np.testing.assert_array_equal(library[-1].actor[name], value.numpy())
    assert library[0].critic is None


def test_library_is_read_only() -> None:
    model = trained()
    entry = model.policy_library[0]
    with pytest.raises(ValueError, match="read-only"):
        entry.task[0] = 3.0
    with pytest.raises(ValueError, match="read-only"):
        next(iter(entry.actor.values()))[...] = 0.0
    with pytest.raises(AttributeError):
        model.policy_library = ()  # type: ignore[misc]


def test_periodic_snapshots_and_eviction_rule() -> None:
    model = trained(n_tasks=3, library_size=3, library_snapshot_freq=20)
    # Snapshots at 20, 40 (both task 1), 60, 80 (task 2), 100, 120 (task 3): with room for 3, older
    # snapshots of a task that has a newer one go first, so each task keeps its last snapshot.
    assert [p.timestep for p in model.policy_library] == [40, 80, 120]
    model.set_task([1.0, 1.0])
    model.snapshot_policy()  # every task has one snapshot now: the oldest goes
    assert [p.timestep for p in model.policy_library] == [80, 120, 120]
    assert not model.snapshot_policy()  # the same step and task again: skipped


def test_library_size_zero_keeps_nothing() -> None:
    assert trained(library_size=0).policy_library == ()


@pytest.mark.parametrize(
    ("option", "value", "error"),
    [
        ("library_size", -1, ValueError),
        ("library_size", 2.5, TypeError),  # not an integer
        ("library_snapshot_freq", -3, ValueError),
        ("library_batch", 0, ValueError),
        ("library_train_freq", 0, ValueError),
        ("library_train_freq", 1.5, TypeError),
        ("gpi_collect_steps", "10", TypeError),
        ("library_training", "yes", ValueError),
    ],
)
def test_bad_library_options(option: str, value: object, error: type[Exception]) -> None:
    with pytest.raises(error, match=option):
        tiny(**{option: value})


def test_save_load_round_trip(tmp_path: Path) -> None:
    model = trained()
    obs, acts = sample_obs(model), sample_actions(model)
    model.save(tmp_path / "m.zip")
    loaded = CPeSFASAC.load(tmp_path / "m.zip")
    assert len(loaded.policy_library) == 2
    for a, b in zip(model.policy_library, loaded.policy_library, strict=True):
        np.testing.assert_array_equal(a.task, b.task)
        assert a.timestep == b.timestep
        for name in a.actor:
            np.testing.assert_array_equal(a.actor[name], b.actor[name])
    np.testing.assert_array_equal(loaded.library_q_values(obs, acts), model.library_q_values(obs, acts))
    np.testing.assert_array_equal(loaded.gpi_predict(obs)[0], model.gpi_predict(obs)[0])


def test_a_smaller_library_size_at_load_evicts_by_the_rule(tmp_path: Path) -> None:
    model = trained(n_tasks=3)
    model.save(tmp_path / "model")
    assert len(model.policy_library) == 3
    kept = CPeSFASAC.load(tmp_path / "model", library_size=2)
    expected = [
        record["timestep"]
        for i, record in enumerate(model._library_records)
        if i != model.library._eviction_index()
    ]
    assert [record["timestep"] for record in kept._library_records] == expected
    assert len(CPeSFASAC.load(tmp_path / "model", library_size=0).policy_library) == 0


def test_zip_without_library_still_loads(tmp_path: Path) -> None:
    model = trained()
    model.save(tmp_path / "m.zip")
    # Rewrite the zip as a version without libraries wrote it: no library attributes in its data.
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    for key in [k for k in data if "library" in k or k in ("gpi_collect_steps", "algorithm_class")]:
        del data[key]
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(tmp_path / "old.zip", "w") as archive:
        for name, raw in entries.items():
            archive.writestr(name, raw)
    old = CPeSFASAC.load(tmp_path / "old.zip")
    assert old.policy_library == () and old.library_size == 16 and old.library_training
    assert old.library_q_values(sample_obs(old), sample_actions(old)).shape == (5, 0)


# --- values through χ ------------------------------------------------------------------------------


def test_library_q_values_equal_psi_of_the_snapshots_chi_by_hand() -> None:
    model = trained(task=[1.0, 0.0])
    obs, acts = sample_obs(model), sample_actions(model)
    w = np.array([0.3, -0.7])
    values = model.library_q_values(obs, acts, w=w)
    assert values.shape == (5, 2)
    for i, entry in enumerate(model.policy_library):
        actor = copy.deepcopy(model.actor)
        actor.load_state_dict({k: th.tensor(v) for k, v in entry.actor.items()})
        with th.no_grad():
            chi = model.critic.encoder(linear_layers(actor))  # χ_i exactly as for a live actor
            scaled = th.as_tensor(model.policy.scale_action(acts))
            psi = model.critic(th.as_tensor(obs), scaled, chi)  # (n, heads, d+1)
        expected = (psi.numpy() @ np.append(w, 1.0)).min(axis=1)
        np.testing.assert_allclose(values[:, i], expected, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(model.library_psi(obs, acts)[:, i], psi.numpy(), rtol=1e-5, atol=1e-6)


def test_library_psi_of_an_empty_library_has_no_policy_column() -> None:
    model = tiny()
    obs, acts = sample_obs(model), sample_actions(model)
    assert model.library_psi(obs, acts).shape == (5, 0, 2, 3)  # 2 heads, d + 1 = 3
    assert model.library_q_values(obs, acts).shape == (5, 0)


def test_current_actor_in_the_library_values_as_q_values() -> None:
    model = trained()
    model.snapshot_policy()  # no-op: the schedule's last task end already holds this actor
    obs, acts = sample_obs(model), sample_actions(model)
    np.testing.assert_allclose(
        model.library_q_values(obs, acts)[:, -1], model.q_values(obs, acts).min(axis=1), rtol=1e-5, atol=1e-6
    )


def test_batched_chi_equals_one_policy_at_a_time() -> None:
    model = trained()
    rows = model.library.rows()
    chis = model.critic.encoder.encode_many(rows)
    for i in range(len(rows)):
        th.testing.assert_close(chis[i], model.critic.encoder.encode(rows[i]), rtol=1e-5, atol=1e-6)
    obs, acts = th.as_tensor(sample_obs(model)), th.as_tensor(sample_actions(model))
    with th.no_grad():
        together = model.critic(obs, acts, chis)
        for i in range(len(chis)):
            th.testing.assert_close(together[i], model.critic(obs, acts, chis[i]), rtol=1e-5, atol=1e-6)


def test_sf_sac_has_no_library() -> None:
    model = trained(policy_kwargs={**TINY, "repr_dim": 0})
    assert model.policy_library == () and not model.keeps_library
    with pytest.raises(ValueError, match="cannot tell policies apart"):
        model.gpi_predict(sample_obs(model))


# --- GPI ---------------------------------------------------------------------------------------------


def _values_peaking_at(model: Any, target: th.Tensor) -> Any:
    """A stand-in for ψ whose value for every policy is -(a - target)², largest at ``target``."""

    def psi_at(obs: th.Tensor, actions: th.Tensor, current: bool) -> th.Tensor:
        n_policies = len(model.policy_library) + int(current)
        value = -((actions - target) ** 2).sum(dim=-1)  # (batch,)
        psi = th.zeros(n_policies, len(actions), 2, model.phi_dim + 1)
        psi[..., -1] = value[:, None]  # w̄'s last entry is 1: Q = value for every policy and head
        return psi

    return psi_at


@pytest.mark.parametrize("winner", ["library", "current"])
def test_gpi_acts_with_the_best_valued_candidate(winner: str, monkeypatch: pytest.MonkeyPatch) -> None:
    model = trained()
    obs = sample_obs(model, 1)
    library_action = model.library_predict(obs, 0)[0]
    current_action = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(library_action, current_action)
    best = library_action if winner == "library" else current_action
    target = th.as_tensor(model.policy.scale_action(best), dtype=th.float32)
    monkeypatch.setattr(model.library, "psi_at", _values_peaking_at(model, target))
    np.testing.assert_allclose(model.gpi_predict(obs)[0], best, rtol=1e-6)


def test_gpi_takes_the_max_over_policies_of_each_action() -> None:
    model = trained(CPeSFADiscreteSAC, env=gym.make("cpesfa/ReacherDiscrete-v0"), policy_kwargs=TINY)
    n_policies = len(model.policy_library) + 1
    q = th.zeros(n_policies, 1, 2, 9, model.phi_dim + 1)
    q[0, :, :, 3, -1] = 5.0  # policy 0 values action 3 at 5
    q[1, :, :, 7, -1] = 9.0  # policy 1 values action 7 at 9: the GPI action
    q[1, :, 1, 7, -1] = 8.0  # min over heads: 8
    q[-1, :, :, 2, -1] = 7.0
    model._policies_psi = lambda obs, actions, current: q  # type: ignore[method-assign]
    obs = sample_obs(model, 1)
    assert model.gpi_predict(obs, w=[0.0, 0.0, 0.0, 0.0])[0].tolist() == [7]
    assert model.gpi_q_values(obs, np.array([3]), w=[0.0, 0.0, 0.0, 0.0]).tolist() == [5.0]


def test_gpi_predict_batch_and_single_observation() -> None:
    model = trained()
    obs = sample_obs(model, 4)
    batch, state = model.gpi_predict(obs)
    assert state is None and batch.shape == (4, 1)
    single, _ = model.gpi_predict(obs[0])
    np.testing.assert_allclose(single, batch[0], rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(batch) <= 1.0)  # in the env's units, inside its bounds


def test_gpi_predict_takes_predicts_keywords_in_sb3s_evaluation() -> None:
    model = trained()

    class ByGPI:
        def predict(self, observation: np.ndarray, **kwargs: Any) -> tuple[np.ndarray, None]:
            return model.gpi_predict(observation, **kwargs)

    returns, _ = evaluate_policy(ByGPI(), LineEnv(), n_eval_episodes=2, deterministic=True)  # type: ignore[arg-type]
    assert np.isfinite(returns)


def test_building_the_library_actors_draws_no_random_numbers() -> None:
    """The library's actor copies are built (weights initialised, then overwritten) outside the
    global RNG's stream: the first library-training step of a task draws what it would draw anyway."""
    model = trained()
    model.library._cache.clear()
    state = th.random.get_rng_state()
    actors = model.library.actors()
    assert len(actors) == len(model.policy_library) > 0
    assert th.equal(th.random.get_rng_state(), state)


def test_gpi_collection_acts_by_gpi_for_the_first_steps_of_a_task(monkeypatch: pytest.MonkeyPatch) -> None:
    model = tiny(gpi_collect_steps=15)
    calls: list[int] = []
    original = model.gpi_predict

    def counting(obs: Any, w: object = None, deterministic: bool = True) -> Any:
        calls.append(model.num_timesteps)
        assert not deterministic  # collection explores
        return original(obs, w=w, deterministic=deterministic)

    monkeypatch.setattr(model, "gpi_predict", counting)
    schedule = TaskScheduleCallback(TASKS[:2], steps_per_task=40)
    model.learn(schedule.total_timesteps, callback=schedule)
    # Task 1 has an empty library (no GPI); task 2 starts at step 40: steps 40..54 act by GPI.
    assert calls == list(range(40, 55))


# --- library training ------------------------------------------------------------------------------


def test_library_training_fits_library_chi_through_the_encoder() -> None:
    model = trained(library_training=True, library_batch=2)
    data = model.replay_buffer.sample(16)
    index = model.library.sample(model.library_batch)
    assert index is not None and sorted(index.tolist()) == [0, 1]
    model.critic.optimizer.zero_grad()
    model.actor.optimizer.zero_grad()
    loss = model.library_loss(data, th.tensor(0.1), index)
    loss.backward()
    assert th.isfinite(loss) and loss > 0
    encoder_grads = [p.grad for p in model.critic.encoder.parameters() if p.grad is not None]
    assert encoder_grads and any(g.abs().sum() > 0 for g in encoder_grads)
    assert all(p.grad is None for p in model.actor.parameters())  # targets and χ_i need no actor gradient


@pytest.mark.parametrize("cls", [CPeSFASAC, CPeSFADiscreteSAC])
def test_library_train_freq_fits_the_library_in_one_step_of_every_n(cls: type) -> None:
    env = gym.make("cpesfa/ReacherDiscrete-v0") if cls is CPeSFADiscreteSAC else None
    model = trained(cls, library_train_freq=3, **({} if env is None else {"env": env}))
    fits = [model._library_batch(16) is not None for _ in range(9)]
    assert sum(fits) == 3 and all(fits[k] == fits[k + 3] for k in range(6))
    every = trained(cls, library_train_freq=1, **({} if env is None else {"env": env}))
    assert all(every._library_batch(16) is not None for _ in range(3))


@pytest.mark.parametrize(("cls", "freq"), [(CPeSFASAC, 2), (CPeSFADiscreteSAC, 1)])
def test_library_train_freq_defaults(cls: type, freq: int) -> None:
    env = gym.make("cpesfa/ReacherDiscrete-v0") if cls is CPeSFADiscreteSAC else None
    model = trained(cls, **({} if env is None else {"env": env}))
    fits = [model._library_batch(16) is not None for _ in range(4)]
    assert model.library_train_freq == freq and sum(fits) == 4 // freq


def test_library_training_changes_the_update_only_when_on() -> None:
    off = trained(library_training=False)
    on = trained()
    assert (
        on.library_training
        and tiny(CPeSFADiscreteSAC, env=gym.make("cpesfa/ReacherDiscrete-v0")).library_training
    )
    turns = range(on.library_train_freq)  # a fit in one step of every library_train_freq
    assert all(off._library_batch(16) is None for _ in turns)
    assert any(on._library_batch(16) is not None for _ in turns)
    same = [th.equal(a, b) for a, b in zip(off.critic.parameters(), on.critic.parameters(), strict=True)]
    assert not all(same)  # task 2's updates also fitted the task-1 snapshot


def _critic_gradients(model: Any, loss: th.Tensor) -> list[th.Tensor]:
    model.critic.optimizer.zero_grad()
    loss.backward()
    return [p.grad.clone() for p in model.critic.parameters() if p.grad is not None]


@pytest.mark.parametrize("discrete", [False, True], ids=["cpesfa_sac", "cpesfa_discrete"])
def test_the_joint_library_pass_computes_the_separate_losses_gradient(discrete: bool) -> None:
    """Training passes the current actor and the library policies through the encoder and the critic
    as one batch; its loss and gradient are the current actor's loss plus ``library_loss`` computed
    apart, up to float32 rounding of the batched products (1e-5 relative)."""
    if discrete:
        model = trained(
            CPeSFADiscreteSAC,
            env=gym.make("cpesfa/ReacherDiscrete-v0"),
            library_training=True,
            library_batch=2,
        )
    else:
        model = trained(n_tasks=3, library_training=True, library_batch=2)
    data = model.replay_buffer.sample(16)
    ent_coef = th.tensor(0.1)
    rows = model.critic.actor_rows(model._actor_layers)
    target = model.sf_target(data, ent_coef)
    model.library.actors()  # built (and their initialisation drawn) before the seeded draws
    th.manual_seed(3)  # the same library draw and next actions on both paths
    library = model._library_batch_at(model.library.sample(2), len(data.observations))
    with th.no_grad():
        targets = type(model).library_target_function(
            Steps(model._step.module, functional=False),
            model,
            data,
            library,
            ent_coef,
            model._target_bounds(),
        )
    joint, _ = critic_loss(
        model.actor, model.critic, type(model).pairs_psi, rows, data.observations, data.actions, target,
        model._loss_metric, library, targets,
    )  # fmt: skip
    joint_grads = _critic_gradients(model, joint)
    th.manual_seed(3)
    index = model.library.sample(2)
    chi = model.critic.represent(model._actor_layers)
    pairs = type(model).pairs_psi(model.critic, data.observations, data.actions, chi)
    separate = model.sf_critic_loss(pairs, target) + model.library_loss(data, ent_coef, index)
    separate_grads = _critic_gradients(model, separate)
    assert index is not None and len(index) == 2
    assert joint.item() == pytest.approx(separate.item(), rel=1e-5)
    assert len(joint_grads) == len(separate_grads)
    for a, b in zip(joint_grads, separate_grads, strict=True):
        th.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_discrete_library_training_runs() -> None:
    model = trained(
        CPeSFADiscreteSAC,
        env=gym.make("cpesfa/ReacherDiscrete-v0"),
        policy_kwargs=TINY,
        library_training=True,
    )
    data = model.replay_buffer.sample(16)
    loss = model.library_loss(data, th.tensor(0.1), th.tensor([0, 1]))
    assert th.isfinite(loss) and loss > 0


# --- the per-policy-critic peer --------------------------------------------------------------------


def test_sfgpisac_values_each_policy_with_its_own_critic() -> None:
    model = trained(SFGPISAC)
    assert model.policy.repr_dim == 0
    obs, acts = sample_obs(model), sample_actions(model)
    values = model.library_q_values(obs, acts)
    for i, entry in enumerate(model.policy_library):
        assert entry.critic is not None
        critic = copy.deepcopy(model.critic)
        critic.load_state_dict({k: th.tensor(v) for k, v in entry.critic.items()})
        with th.no_grad():
            psi = critic(th.as_tensor(obs), th.as_tensor(model.policy.scale_action(acts)), None)
        expected = (psi.numpy() @ np.append(model.task, 1.0)).min(axis=1)
        np.testing.assert_allclose(values[:, i], expected, rtol=1e-5, atol=1e-6)
    assert model.gpi_predict(obs)[0].shape == (5, 1)


def test_sfgpisac_options() -> None:
    with pytest.raises(ValueError, match="repr_dim must be 0"):
        tiny(SFGPISAC, policy_kwargs={"repr_dim": 4})
    with pytest.raises(ValueError, match="library_training"):
        tiny(SFGPISAC, library_training=True)


# --- cpesfa eval --gpi -----------------------------------------------------------------------------

runner = CliRunner()
TRAIN = [
    "train", "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "60", "--eval-freq", "60",
    "--eval-episodes", "1", "--seed", "0", "--no-progress",
    "-params", "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}",
    "learning_starts:30", "batch_size:16",
]  # fmt: skip


def invoke(*args: str | os.PathLike[str]) -> Any:
    return runner.invoke(app, [os.fspath(arg) for arg in args], env={"COLUMNS": "200"})


def _train(logs: Path, algo: str, *extra: str) -> Path:
    args = [a.replace("repr_dim:4", "repr_dim:0") if algo in ("sf_sac", "sf_sac_gpi") else a for a in TRAIN]
    if algo == "sac":
        args = [a for a in args if not a.startswith("policy_kwargs")]
    result = invoke(*args, "--algo", algo, "-f", logs, *extra)
    assert result.exit_code == 0, result.output
    return logs / algo / "cpesfa-Reacher-v0_1" / "cpesfa-Reacher-v0.zip"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("logs")


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac_gpi"])
def test_eval_gpi_through_the_cli(logs: Path, algo: str) -> None:
    model = _train(logs, algo)
    result = invoke("eval", model, "--gpi", "--n-episodes", "1", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["acting"] == "gpi" and data["algo"] == algo and "GPI" in data["value_estimate"]
    assert [task["task_id"] for task in data["tasks"]] == [1, 2]
    plain = json.loads(invoke("eval", model, "--n-episodes", "1", "--json").stdout)
    assert plain["acting"] == "policy" and set(plain) == set(data)
    table = invoke("eval", model, "--gpi", "--n-episodes", "1")
    assert table.exit_code == 0 and "acting by GPI" in table.stdout


@pytest.mark.parametrize(
    ("algo", "message"),
    [("sf_sac", "without one (repr_dim 0)"), ("sac", "holds a sac model (SB3 SAC as is: its buffer")],
)
def test_eval_gpi_refuses_models_without_a_library(logs: Path, algo: str, message: str) -> None:
    result = invoke("eval", _train(logs, algo), "--gpi")
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and message in result.stderr


def test_eval_gpi_refuses_an_empty_library(logs: Path, tmp_path: Path) -> None:
    source = _train(logs, "cpesfa_sac") if not (logs / "cpesfa_sac").exists() else None
    path = source or logs / "cpesfa_sac" / "cpesfa-Reacher-v0_1" / "cpesfa-Reacher-v0.zip"
    model = CPeSFASAC.load(path)
    model._library_records = []
    target = path.parent / "empty-library.zip"
    model.save(target)
    result = invoke("eval", target, "--gpi")
    assert result.exit_code == 2 and "empty policy library (saved before any task" in result.stderr
    model.library_size = 0
    model.save(target)
    result = invoke("eval", target, "--gpi")
    assert (
        result.exit_code == 2 and "empty policy library (it was trained with library_size 0)" in result.stderr
    )


def test_models_of_float64_observation_envs_evaluate_on_float32_envs() -> None:
    from gymnasium import spaces

    from sb3_cpesfa.experiment.env_specs import same_space

    old = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
    assert same_space(old, spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32))
    assert not same_space(old, spaces.Box(-np.inf, np.inf, shape=(7,), dtype=np.float32))
    assert not same_space(old, spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32))
    assert not same_space(spaces.Discrete(3), spaces.Discrete(4))


# --- evaluating by GPI during training (eval_gpi) -----------------------------------------------------


def _schedule_run(eval_gpi: bool) -> tuple[Any, TaskScheduleCallback]:
    model = tiny()
    schedule = TaskScheduleCallback(
        TASKS[:2], steps_per_task=40, eval_env=LineEnv(), eval_freq=20, n_eval_episodes=2, eval_gpi=eval_gpi
    )
    model.learn(schedule.total_timesteps, callback=schedule)
    return model, schedule


def test_eval_gpi_records_gpi_episodes_and_leaves_training_unchanged(tmp_path: Path) -> None:
    plain_model, plain = _schedule_run(eval_gpi=False)
    gpi_model, gpi = _schedule_run(eval_gpi=True)
    for a, b in zip(plain_model.policy.parameters(), gpi_model.policy.parameters(), strict=True):
        assert th.equal(a, b)
    assert plain.evaluations_results_gpi == [] and plain.evaluations_timesteps == gpi.evaluations_timesteps
    assert np.shape(gpi.evaluations_results_gpi) == np.shape(gpi.evaluations_results) == (4, 2)
    gpi.save_evaluations(tmp_path / "evaluations.npz")
    plain.save_evaluations(tmp_path / "plain.npz")
    with np.load(tmp_path / "evaluations.npz") as saved, np.load(tmp_path / "plain.npz") as without:
        assert saved["results_gpi"].shape == saved["results"].shape == (4, 2)
        assert "results_gpi" not in without


def test_eval_gpi_needs_a_model_that_acts_by_gpi() -> None:
    from stable_baselines3 import SAC

    schedule = TaskScheduleCallback(
        TASKS[:1], steps_per_task=20, eval_env=LineEnv(), eval_freq=10, eval_gpi=True
    )
    model = SAC("MlpPolicy", LineEnv(), learning_starts=10, batch_size=8, seed=0)
    with pytest.raises(ValueError, match="eval_gpi needs a model that acts by GPI"):
        model.learn(schedule.total_timesteps, callback=schedule)


def test_eval_gpi_through_train_and_report(logs: Path, tmp_path: Path) -> None:
    gpi_logs = tmp_path / "gpi"
    model = _train(gpi_logs, "cpesfa_sac", "--eval-gpi", "--eval-freq", "40")
    with np.load(model.parent / "evaluations.npz") as data:
        assert data["results_gpi"].shape == data["results"].shape
    result = invoke("report", gpi_logs, "-o", tmp_path / "report")
    assert result.exit_code == 0, result.output
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| cpesfa_sac (GPI) | 1 |" in report and "| cpesfa_sac | 1 |" in report
    assert "1 finished run(s)" in report
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert set(summary["groups"][0]["algorithms"]) == {"cpesfa_sac", "cpesfa_sac (GPI)"}


@pytest.mark.parametrize("command", ["train", "benchmark"])
def test_eval_gpi_refuses_algorithms_without_a_library(tmp_path: Path, command: str) -> None:
    if command == "train":
        args = ["train", "--algo", "sf_sac", "--env", "reacher", "--eval-gpi", "-f", tmp_path]
    else:
        args = ["benchmark", "--algos", "sf_sac,sac", "--env", "reacher", "--eval-gpi", "-f", tmp_path]
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    assert (
        "Traceback" not in result.output
        and "--eval-gpi needs an algorithm with a policy library" in result.stderr
    )
    assert "cpesfa_sac, sf_sac_gpi, cpesfa_discrete" in result.stderr
    if command == "train":
        assert "keeps none (CPeSFA-SAC without policy representation" in result.stderr
    assert not any(tmp_path.iterdir())


def test_gpi_with_sigma_points_adds_candidates_and_never_lowers_the_gpi_value() -> None:
    model = trained()
    obs = sample_obs(model, 6)
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        means = model.library.candidates(obs_tensor, deterministic=True)
        spread = model.library.candidates(obs_tensor, deterministic=True, spread=1.5)
        mean, log_std, _ = model.actor.get_action_dist_params(obs_tensor)
    dim = model.action_space.shape[0]
    assert spread.shape == (len(means) * (1 + 2 * dim), 6, dim)
    th.testing.assert_close(spread[: len(means)], means)
    first_shift = mean.clone()
    first_shift[:, 0] += 1.5 * log_std.exp()[:, 0]
    th.testing.assert_close(spread[len(means) + (len(means) - 1) * 2 * dim], th.tanh(first_shift))
    plain, _ = model.gpi_predict(obs, deterministic=True)
    assert np.array_equal(model.gpi_predict(obs, deterministic=True, spread=0)[0], plain)
    wider, _ = model.gpi_predict(obs, deterministic=True, spread=1.5)
    assert np.all(model.library.gpi_q_values(obs, wider) >= model.library.gpi_q_values(obs, plain) - 1e-6)


@pytest.mark.parametrize(
    ("spread", "deterministic", "error", "message"),
    [
        (-1.0, True, ValueError, ">= 0"),
        ("1", True, TypeError, "a number"),
        (1.0, False, ValueError, "deterministic"),
    ],
)
def test_gpi_refuses_a_spread_it_cannot_take(
    spread: Any, deterministic: bool, error: type, message: str
) -> None:
    model = trained()
    with pytest.raises(error, match=message):
        model.gpi_predict(sample_obs(model, 2), deterministic=deterministic, spread=spread)


def test_discrete_gpi_refuses_a_spread() -> None:
    model = trained(CPeSFADiscreteSAC, env=gym.make("cpesfa/ReacherDiscrete-v0"))
    with pytest.raises(ValueError, match="discrete GPI already compares every action"):
        model.gpi_predict(sample_obs(model, 2), deterministic=True, spread=1.0)


# --- policy switching ----------------------------------------------------------------------------------


def test_switching_values_each_candidate_under_its_own_policy(monkeypatch: pytest.MonkeyPatch) -> None:
    model = trained()
    obs = sample_obs(model, 1)
    n_policies = len(model.policy_library) + 1
    assert n_policies == 3
    # values[j][c]: policy j's value of candidate c. GPI takes the largest of any column (candidate 0,
    # valued 9 by policy 1); switching the largest of the diagonal (candidate 1, valued 3 by its own policy).
    values = th.tensor([[1.0, 0.0, 0.0], [9.0, 3.0, 0.0], [0.0, 0.0, 2.0]])

    def psi_at(obs: th.Tensor, actions: th.Tensor, current: bool) -> th.Tensor:
        psi = th.zeros(n_policies, len(actions), 2, model.phi_dim + 1)
        psi[..., -1] = values[:, :, None]  # one observation: the batch is the candidates, in order
        return psi

    monkeypatch.setattr(model.library, "psi_at", psi_at)
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        candidates = model.library._env_actions(
            model.library.candidates(obs_tensor, deterministic=True), True
        )
    assert not np.allclose(candidates[0], candidates[1])
    np.testing.assert_allclose(model.gpi_predict(obs)[0][0], candidates[0], rtol=1e-6)
    np.testing.assert_allclose(model.gpi_predict(obs, switching=True)[0][0], candidates[1], rtol=1e-6)
    assert model.library.switching_q_values(obs).tolist() == [[1.0, 3.0, 2.0]]
    # Between the two, candidate c is valued share·own + (1 - share)·best: [9 - 8 share, 3, 2].
    np.testing.assert_allclose(model.gpi_predict(obs, switching=0.5)[0][0], candidates[0], rtol=1e-6)
    np.testing.assert_allclose(model.gpi_predict(obs, switching=0.8)[0][0], candidates[1], rtol=1e-6)
    np.testing.assert_allclose(model.gpi_predict(obs, switching=1)[0][0], candidates[1], rtol=1e-6)


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_switching_share_at_its_ends_is_gpi_and_policy_switching(share: float) -> None:
    model = trained()
    obs = sample_obs(model, 8)
    w = [0.3] * model.phi_dim
    np.testing.assert_array_equal(
        model.gpi_predict(obs, w, switching=share)[0], model.gpi_predict(obs, w, switching=bool(share))[0]
    )


@pytest.mark.parametrize("cls", [CPeSFASAC, SFGPISAC, CPeSFADiscreteSAC])
def test_switching_acts_with_the_action_of_the_best_valued_policy(cls: type) -> None:
    env = gym.make("cpesfa/ReacherDiscrete-v0") if cls is CPeSFADiscreteSAC else None
    model = trained(cls, env=env) if env is not None else trained(cls)
    obs = sample_obs(model, 6)
    w = [0.3] * model.phi_dim
    own = model.library.switching_q_values(obs, w)  # (6, policies + current)
    n_library = len(model.policy_library)
    assert own.shape == (6, n_library + 1)
    for j in range(n_library):  # each stored policy's value of its own action, as the library values it
        action = model.library_predict(obs, j)[0]
        np.testing.assert_allclose(
            own[:, j], model.library_q_values(obs, action, w)[:, j], rtol=1e-5, atol=1e-6
        )
    current = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(
        own[:, -1], model.q_values(obs, current, w=w).min(axis=1), rtol=1e-5, atol=1e-6
    )
    actions = [model.library_predict(obs, j)[0] for j in range(n_library)] + [current]
    expected = np.stack([actions[j][i] for i, j in enumerate(own.argmax(axis=1))])
    np.testing.assert_allclose(model.gpi_predict(obs, w, switching=True)[0], expected, rtol=1e-6)


def test_switching_with_sigma_points_values_each_under_its_actor() -> None:
    model = trained()
    obs = sample_obs(model, 4)
    plain = model.library.switching_q_values(obs)
    wider = model.library.switching_q_values(obs, spread=1.0)
    n = plain.shape[1]
    dim = model.action_space.shape[0]
    assert wider.shape == (4, n * (1 + 2 * dim))
    np.testing.assert_allclose(wider[:, :n], plain, rtol=1e-6)
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        candidates = model.library.candidates(obs_tensor, True, spread=1.0).numpy()  # (C, 4, dim), scaled
    last = n + (n - 1) * 2 * dim  # the current actor's first sigma point
    current = model.q_values(obs, model.policy.unscale_action(candidates[last]), w=None).min(axis=1)
    np.testing.assert_allclose(wider[:, last], current, rtol=1e-5, atol=1e-6)


def test_switching_must_be_a_bool_or_a_share() -> None:
    model = trained()
    with pytest.raises(TypeError, match="switching must be True, False or a number in"):
        model.gpi_predict(sample_obs(model, 2), switching="yes")
    for share in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"switching must be a number in \[0, 1\]"):
            model.gpi_predict(sample_obs(model, 2), switching=share)


def test_eval_switching_through_the_cli(logs: Path) -> None:
    model = _train(logs, "cpesfa_sac")
    result = invoke("eval", model, "--gpi", "--switching", "--n-episodes", "1", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["acting"] == "switching" and "policy switching acted on" in data["value_estimate"]
    table = invoke("eval", model, "--gpi", "--switching", "--n-episodes", "1")
    assert table.exit_code == 0 and "acting by policy" in table.stdout and "switching" in table.stdout
    alone = invoke("eval", model, "--switching")
    assert (
        alone.exit_code == 2
        and "give it together with --gpi" in alone.stderr
        and "Traceback" not in alone.output
    )
    assert data["switching_share"] == 1.0


def test_eval_between_gpi_and_switching_through_the_cli(logs: Path) -> None:
    model = _train(logs, "cpesfa_sac")
    result = invoke("eval", model, "--gpi", "--switching-share", "0.5", "--n-episodes", "1", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["acting"] == "switching" and data["switching_share"] == 0.5
    assert "0.5·Q_j(s0, a_j) + (1 - 0.5)·max_k Q_k(s0, a_j)" in data["value_estimate"]
    table = invoke("eval", model, "--gpi", "--switching-share", "0.5", "--n-episodes", "1")
    assert table.exit_code == 0 and "between GPI and policy switching (share 0.5)" in " ".join(
        table.stdout.split()
    )
    gpi = json.loads(invoke("eval", model, "--gpi", "--n-episodes", "1", "--json").stdout)
    assert gpi["switching_share"] is None
    wrong = invoke("eval", model, "--gpi", "--switching-share", "2")
    assert wrong.exit_code == 2 and "switching must be a number in [0, 1]" in wrong.stderr
    assert "Traceback" not in wrong.output
