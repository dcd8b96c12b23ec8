"""The training loop: outputs, resuming, checkpoints that fail clearly, the Python API."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

import coil
from coil.buffer import ReplayBuffer
from coil.config import BufferConfig, NetConfig, RewardConfig, RunConfig, SACConfig, TrainConfig
from coil.sac import SAC
from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import BUFFER, CHECKPOINT, CONFIG, EVAL_SEED, METRIC_COLUMNS, evaluate, load_checkpoint, load_run, make_env, read_config, reset_seed, train


def tiny(out, method="coil-forward", steps=240, **train_kwargs) -> RunConfig:
    return RunConfig(
        train=TrainConfig(method=method, steps=steps, eval_every=120, eval_episodes=2, out=str(out), **train_kwargs),
        sac=SACConfig(warmup_steps=60, batch_size=32),
        net=NetConfig(hidden=16, heads=2),
    )


def extended(run_dir, steps: int) -> RunConfig:
    """The run's own config with a new step target, as ``coil train --resume DIR --steps N`` makes it."""
    config = read_config(run_dir)
    return dataclasses.replace(config, train=dataclasses.replace(config.train, steps=steps, out=str(run_dir)))


def metrics(run_dir):
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def test_a_run_writes_its_config_metrics_and_checkpoint(tmp_path):
    result = train(tiny(tmp_path / "run"))
    run = tmp_path / "run"
    assert result["step"] == 240 and 0.0 <= result["success_rate"] <= 1.0
    rows = metrics(run)
    assert [int(r["step"]) for r in rows] == [120, 240]
    assert list(rows[0]) == list(METRIC_COLUMNS)
    assert read_config(run) == tiny(run)  # config.json round-trips exactly
    state = load_checkpoint(run / CHECKPOINT)
    assert state["step"] == 240 and state["agent"]["updates"] == 90  # 240 - 60 steps after the warm-up, half an update each


def test_evaluation_takes_the_policys_mean_action_unless_asked_to_sample():
    config = tiny("unused")
    env = make_env(config.train)
    agent = SAC(env.observation_space, env.action_space, config.sac, config.net, seed=0)
    taken, act_batch = [], agent.act_batch

    def spy(observations, **kwargs):
        actions = act_batch(observations, **kwargs)
        taken.extend(zip(observations, actions))
        return actions

    agent.act_batch = spy
    evaluate(agent, env, episodes=1)
    assert len(taken) == env.spec.max_episode_steps
    assert all(np.array_equal(a, act_batch([o], deterministic=True)[0]) for o, a in taken)
    taken.clear()
    evaluate(agent, env, episodes=1, deterministic=False)
    assert taken and not any(np.allclose(a, act_batch([o], deterministic=True)[0], atol=1e-3) for o, a in taken)


def test_episodes_side_by_side_are_the_same_episodes_as_one_after_another():
    config = tiny("unused")
    env = make_env(config.train)
    agent = SAC(env.observation_space, env.action_space, config.sac, config.net, seed=0)
    one_by_one = evaluate(agent, env, episodes=7)
    side_by_side = evaluate(agent, [make_env(config.train) for _ in range(3)], episodes=7)  # waves of 3, 3 and 1
    assert side_by_side == pytest.approx(one_by_one)


@pytest.mark.parametrize("method", ["coil-sf", "sparse-gt", "rnd", "oracle"])
def test_every_kind_of_reward_trains(tmp_path, method):
    assert train(tiny(tmp_path / method, method=method, steps=120))["step"] == 120


def test_an_ordinary_gymnasium_env_trains_with_every_default_and_logs_its_return(tmp_path, capsys):
    from coil.cli import main

    # every option but the length at its default: 1,100 steps, so 100 updates after the warm-up
    assert main(["train", "Pendulum-v1", "--method", "extrinsic", "--steps", "1100", "--out", str(tmp_path / "p"), "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["step"] == 1100 and result["success_rate"] == 0.0
    assert -2000 < result["return"] < 0  # Pendulum's reward is a cost, 200 steps an episode
    assert float(metrics(tmp_path / "p")[0]["return"]) == pytest.approx(result["return"], rel=1e-5)


def test_the_reward_model_learns_from_change_rich_batches_and_sac_from_uniform_ones(tmp_path, monkeypatch):
    calls = []
    sample = ReplayBuffer.sample

    def spy(self, batch_size, rng, relabel=0.0, changes=0.0):
        calls.append(changes)
        return sample(self, batch_size, rng, relabel, changes)

    monkeypatch.setattr(ReplayBuffer, "sample", spy)
    config = dataclasses.replace(tiny(tmp_path / "run", steps=120), reward=RewardConfig(change_batch=0.25))
    train(config)
    updates = 30  # 120 - 60 steps after the warm-up, half an update each (the default)
    assert calls == [0.25, 0.0] * updates  # per update: the model's change-rich batch, then the critics' uniform one


def test_a_reward_without_a_model_draws_no_model_batch(tmp_path, monkeypatch):
    calls = []
    sample = ReplayBuffer.sample
    monkeypatch.setattr(ReplayBuffer, "sample", lambda self, *args: calls.append(args) or sample(self, *args))
    train(tiny(tmp_path / "run", method="sparse-gt", steps=120))
    assert len(calls) == 30  # one SAC batch per update, half an update per step after the warm-up


@pytest.mark.parametrize("per_step, updates", [(2.0, 120), (1.0, 60), (0.25, 15), (0.0, 0)])
def test_updates_per_step_sets_the_gradient_steps_after_the_warm_up(tmp_path, per_step, updates):
    config = tiny(tmp_path / "run", method="sparse-gt", steps=120)
    train(dataclasses.replace(config, sac=dataclasses.replace(config.sac, updates_per_step=per_step)))
    assert load_checkpoint(tmp_path / "run" / CHECKPOINT)["agent"]["updates"] == updates  # 60 steps after the warm-up of 60


def test_resume_continues_where_the_run_stopped(tmp_path):
    run = tmp_path / "run"
    train(tiny(run, steps=120, save_buffer=True))
    result = train(extended(run, 240), resume=True)  # the user extends the run
    assert result["step"] == 240
    assert [int(r["step"]) for r in metrics(run)] == [120, 240]
    state = load_checkpoint(run / CHECKPOINT)
    assert state["agent"]["updates"] == 90  # the update counter carried over: half an update per step after the warm-up
    saved = torch.load(run / BUFFER, weights_only=True)
    assert saved["size"] == 240 and saved["step"] == 240  # and so did the saved replay buffer
    assert read_config(run).train.steps == 240  # the new target is the run's own


def test_a_resumed_run_never_resets_training_with_an_evaluation_seed():
    """seed + step, the old rule, was evaluation episode 0 after a resume at step 10,000, and the
    campaigns' first fresh episode after one at 50,000."""
    evaluation = set(range(EVAL_SEED, EVAL_SEED + 1_000)) | set(range(FRESH_SEED, FRESH_SEED + FRESH_EPISODES))
    assert [reset_seed(seed, 0) for seed in range(5)] == list(range(5))  # a new run: its own seed
    resumed = [reset_seed(seed, step) for seed in range(5) for step in range(2_500, 1_000_001, 2_500)]
    assert not evaluation & set(resumed)
    assert reset_seed(3, 50_000) == reset_seed(3, 50_000)  # a resume repeats


def test_on_evaluation_sees_each_row_of_metrics_csv_once_its_checkpoint_is_written(tmp_path):
    run, seen = tmp_path / "run", []

    def on_evaluation(row):
        seen.append((row, load_checkpoint(run / CHECKPOINT)["step"]))

    train(tiny(run, steps=120), on_evaluation=on_evaluation)
    train(extended(run, 240), resume=True, on_evaluation=on_evaluation)
    assert [checkpoint_step for _, checkpoint_step in seen] == [120, 240]
    assert [{k: f"{v:.6g}" if isinstance(v, float) else str(v) for k, v in row.items()} for row, _ in seen] == metrics(run)


def test_resume_refuses_another_config_or_a_missing_checkpoint(tmp_path):
    run = tmp_path / "run"
    train(tiny(run, steps=120))
    other = extended(run, 240)
    other = dataclasses.replace(other, sac=dataclasses.replace(other.sac, gamma=0.9))
    with pytest.raises(ValueError, match="only the number of steps"):
        train(other, resume=True)
    (run / CHECKPOINT).unlink()
    before = (run / "metrics.csv").read_text()
    with pytest.raises(ValueError, match="no checkpoint.pt"):
        train(extended(run, 240), resume=True)
    assert (run / "metrics.csv").read_text() == before  # nothing lost


def test_a_moved_run_directory_resumes_where_it_now_is(tmp_path):
    train(tiny(tmp_path / "old", steps=120))
    (tmp_path / "old").rename(tmp_path / "new")
    assert train(extended(tmp_path / "new", 240), resume=True)["out"] == str(tmp_path / "new")
    assert [int(r["step"]) for r in metrics(tmp_path / "new")] == [120, 240]
    assert not (tmp_path / "old").exists()


def test_a_moved_run_loads_for_analysis_with_its_buffer_of_the_checkpoints_step(tmp_path):
    train(tiny(tmp_path / "old", steps=120, save_buffer=True))
    (tmp_path / "old").rename(tmp_path / "new")
    run = load_run(tmp_path / "new")
    assert run.out == tmp_path / "new" and run.config.train.out == str(tmp_path / "new")
    assert len(run.buffer) == 0  # the buffer waits to be asked for
    assert run.restore_buffer() and len(run.buffer) == 120
    saved = torch.load(tmp_path / "new" / BUFFER, weights_only=True)
    np.testing.assert_array_equal(run.buffer.action[:120], saved["arrays"]["action"].numpy())
    run.step += 5  # a buffer of another step than the checkpoint's is not this run's
    assert not run.restore_buffer()


def test_a_truncated_or_foreign_checkpoint_is_a_clear_error(tmp_path):
    train(tiny(tmp_path / "run", steps=120))
    path = tmp_path / "run" / CHECKPOINT
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable coil checkpoint"):
        load_checkpoint(path)
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="not a coil checkpoint"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "nowhere.pt")
    with pytest.raises(ValueError, match="not a coil run directory"):
        read_config(tmp_path)


def test_config_from_a_foreign_file_is_rejected():
    with pytest.raises(ValueError, match="sections"):
        RunConfig.from_dict({"train": {}, "optimiser": {}})
    with pytest.raises(ValueError, match="stepz"):
        RunConfig.from_dict({"train": {"stepz": 3}})


def test_train_is_the_python_api(tmp_path):
    assert coil.train is train
    assert dataclasses.is_dataclass(RunConfig())


def test_init_from_starts_a_new_run_from_a_pretrained_ones_networks(tmp_path):
    source = tmp_path / "pre"
    train(tiny(source, steps=200))
    tuned = tiny(tmp_path / "tuned", steps=60)
    tuned = dataclasses.replace(
        tuned,
        train=dataclasses.replace(tuned.train, init_from=str(source), num_objects=4, object_scale=0.66),
        sac=dataclasses.replace(tuned.sac, warmup_steps=100),  # no updates: the weights stay the source's
    )
    result = train(tuned)
    assert result["step"] == 60
    before, after = load_checkpoint(source / CHECKPOINT), load_checkpoint(tmp_path / "tuned" / CHECKPOINT)
    for name in ("actor", "critic"):
        for key, value in before["agent"][name].items():
            assert torch.equal(value, after["agent"][name][key]), (name, key)
    assert json.loads((tmp_path / "tuned" / CONFIG).read_text())["train"]["init_from"] == str(source)

    wider = dataclasses.replace(tuned, train=dataclasses.replace(tuned.train, out=str(tmp_path / "wider")), net=NetConfig(hidden=32, heads=2))
    with pytest.raises(ValueError, match="cannot fine-tune"):
        train(wider)


def test_resume_without_the_saved_buffer_refills_it_and_an_oracle_buffer_keeps_its_extras(tmp_path, caplog):
    run = tmp_path / "run"
    train(tiny(run, method="oracle", steps=120, save_buffer=True))
    saved = torch.load(run / BUFFER, weights_only=True)
    assert saved["extras"]["oracle"].shape == (120, 3, 3)  # every goal's reward
    (run / BUFFER).unlink()
    with caplog.at_level("WARNING", logger="coil.trainer"):
        train(extended(run, 240), resume=True)
    assert "refills from the current policy" in caplog.text
    assert torch.load(run / BUFFER, weights_only=True)["size"] == 120  # only what came after the resume


def test_an_evaluation_logged_after_the_last_checkpoint_is_redone_not_duplicated(tmp_path):
    run = tmp_path / "run"
    train(tiny(run, steps=120))
    with (run / "metrics.csv").open("a") as f:  # killed after logging step 240 but before its checkpoint
        f.write("240,0.5" + "," * (len(METRIC_COLUMNS) - 2) + "\n")
    train(extended(run, 240), resume=True)
    assert [int(r["step"]) for r in metrics(run)] == [120, 240]
    assert metrics(run)[-1]["wall_s"] != ""  # the real evaluation, not the stale row (which had no wall time)


@pytest.mark.parametrize("method, relabels", [("coil-forward", True), ("coil-sf", True), ("rnd", True), ("sparse-gt", False), ("oracle", True)])
def test_goals_are_relabelled_only_where_the_reward_is_computed_from_the_batch_or_stored_for_every_goal(tmp_path, method, relabels):
    from coil.trainer import Run

    config = dataclasses.replace(tiny(tmp_path / method, method=method), buffer=BufferConfig(relabel=0.5))
    # Sparse-GT's stored reward belongs to the episode's goal: relabelling it would lie; the oracle stores every goal's
    assert Run(config).relabel == (0.5 if relabels else 0.0)


def test_the_oracle_needs_an_env_it_can_intervene_on(tmp_path):
    config = dataclasses.replace(tiny(tmp_path / "p", method="oracle"), train=TrainConfig(env_id="Pendulum-v1", method="oracle", out=str(tmp_path / "p")))
    with pytest.raises(ValueError, match="intervene"):
        train(config)


@pytest.mark.parametrize("method", ["coil-forward", "coil-sf", "oracle"])
def test_two_seeded_runs_are_identical_but_for_the_clock(tmp_path, method):
    from coil.trainer import named_tensors

    for name in ("a", "b"):
        train(tiny(tmp_path / name, method=method, steps=240))
    columns = [k for k in METRIC_COLUMNS if k not in ("steps_per_second", "wall_s")]
    assert [[r[k] for k in columns] for r in metrics(tmp_path / "a")] == [[r[k] for k in columns] for r in metrics(tmp_path / "b")]
    a, b = (list(named_tensors(load_checkpoint(tmp_path / name / CHECKPOINT))) for name in ("a", "b"))
    assert len(a) == len(b) > 50 and all(m == n and torch.equal(x, y) for (m, x), (n, y) in zip(a, b))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("method", ["coil-forward", "coil-sf", "oracle"])
def test_a_run_trains_end_to_end_on_a_cuda_device(tmp_path, method):
    config = tiny(tmp_path / method, method=method, steps=120)
    config = dataclasses.replace(config, sac=dataclasses.replace(config.sac, device="cuda"))
    assert train(config)["step"] == 120
    assert all(t.device.type == "cpu" for t in _all_tensors(load_checkpoint(tmp_path / method / CHECKPOINT)))  # loaded to the CPU


def _all_tensors(state):
    from coil.trainer import named_tensors

    return [t for _, t in named_tensors(state)]
