"""The training loop: outputs, resuming, checkpoints that fail clearly, the Python API."""

from __future__ import annotations

import csv
import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import coil
from coil.buffer import Obs, ReplayBuffer
from coil.config import BufferConfig, NetConfig, RewardConfig, RunConfig, SACConfig, TrainConfig
from coil.sac import SAC
from coil.trainer import BUFFER, CHECKPOINT, CONFIG, METRIC_COLUMNS, evaluate, load_agent, load_checkpoint, make_env, near_distance, read_config, reset_near, train


def tiny(out, method="coil-forward", steps=240, **train_kwargs) -> RunConfig:
    return RunConfig(
        train=TrainConfig(method=method, steps=steps, eval_every=120, eval_episodes=2, out=str(out), **train_kwargs),
        sac=SACConfig(warmup_steps=60, batch_size=32),
        net=NetConfig(hidden=16, heads=2),
    )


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
    assert state["step"] == 240 and state["agent"]["updates"] == 240 - 60


def test_evaluation_takes_the_policys_mean_action_unless_asked_to_sample():
    config = tiny("unused")
    env = make_env(config.train)
    agent = SAC(env.observation_space, env.action_space, config.sac, config.net, seed=0)
    taken = []
    act = agent.act
    agent.act = lambda obs, **kwargs: taken.append((obs, act(obs, **kwargs))) or taken[-1][1]
    evaluate(agent, env, episodes=1)
    assert all(np.array_equal(a, act(o, deterministic=True)) for o, a in taken)
    taken.clear()
    evaluate(agent, env, episodes=1, deterministic=False)
    assert not any(np.allclose(a, act(o, deterministic=True), atol=1e-3) for o, a in taken)


@pytest.mark.parametrize("method", ["coil-sf", "sparse-gt", "rnd", "oracle"])
def test_every_kind_of_reward_trains(tmp_path, method):
    assert train(tiny(tmp_path / method, method=method, steps=120))["step"] == 120


@pytest.mark.parametrize("method", ["coil-forward", "sparse-gt"])
def test_a_run_learns_from_n_step_returns(tmp_path, method):
    config = tiny(tmp_path / method, method=method, steps=120)
    config = dataclasses.replace(config, sac=dataclasses.replace(config.sac, n_step=4))
    assert train(config)["step"] == 120
    assert load_checkpoint(tmp_path / method / CHECKPOINT)["agent"]["updates"] == 120 - 60


def test_a_run_explores_with_coloured_noise_when_asked(tmp_path):
    def lag1(run_dir):  # autocorrelation of the collected actions after the warm-up, within episodes
        actions = torch.load(run_dir / BUFFER, weights_only=True)["arrays"]["action"].numpy()[100:200]  # one whole episode
        return np.mean([np.corrcoef(actions[:-1, k], actions[1:, k])[0, 1] for k in range(actions.shape[1])])

    runs = {}
    for color in (0.0, 2.0):
        config = tiny(tmp_path / str(color), steps=240, save_buffer=True)
        train(dataclasses.replace(config, sac=dataclasses.replace(config.sac, noise_color=color)))
        runs[color] = lag1(tmp_path / str(color))
    assert abs(runs[0.0]) < 0.35 and runs[2.0] > 0.6


def test_mean_episodes_act_with_the_policys_mean_from_the_next_episode_on(tmp_path):
    # no gradient steps, so the checkpoint's policy is the one that collected every transition
    config = tiny(tmp_path / "mean", steps=200, save_buffer=True)
    train(dataclasses.replace(config, sac=dataclasses.replace(config.sac, mean_episodes=1.0, updates_per_step=0.0)))
    agent, _, _ = load_agent(tmp_path / "mean")
    arrays = torch.load(tmp_path / "mean" / BUFFER, weights_only=True)["arrays"]
    obs = Obs(arrays["objects"].float(), arrays["agent"].float(), arrays["goal"].long())
    with torch.no_grad():
        mean = agent.actor(agent.actor_encoder(obs), deterministic=True)[0]  # in [-1, 1], as Stacking Box's actions
    gap = (agent.to_unit_action(arrays["action"].float()) - mean).abs().amax(dim=1)
    assert gap[100:200].max() < 1e-5  # the second episode (steps 100-199) takes the mean
    assert gap[60:100].min() > 1e-3  # the first samples after the warm-up (steps 60-99)


@pytest.mark.parametrize("env_id", ["coil/StackingBox-v0", "coil/MagneticBlocks-v0"])
def test_reset_near_puts_a_within_the_distance_of_b_and_keeps_the_rest_of_the_draw(env_id):
    env = gym.make(env_id, num_objects=3)
    env.reset(seed=0)
    rng, far = np.random.default_rng(0), 0
    for _ in range(30):
        obs = reset_near(env, rng, 1.2)
        a, b = obs["goal"]
        assert np.linalg.norm(obs["objects"][a, :2] - obs["objects"][b, :2]) <= 1.2 + 1e-5
        plain = env.reset()[0]
        a, b = plain["goal"]
        far += np.linalg.norm(plain["objects"][a, :2] - plain["objects"][b, :2]) > 1.2
    assert far > 10  # a plain reset usually puts them further apart


def test_start_near_applies_to_training_episodes_only_where_the_env_has_layouts(tmp_path):
    config = tiny(tmp_path / "near", steps=300, save_buffer=True, start_near=1.0, start_near_distance=1.2)
    train(config)
    arrays = torch.load(tmp_path / "near" / BUFFER, weights_only=True)["arrays"]
    for start in (100, 200):  # the first steps of the 2nd and 3rd episodes
        objects, goal = arrays["objects"][start].numpy(), arrays["goal"][start].numpy()
        assert np.linalg.norm(objects[goal[0], :2] - objects[goal[1], :2]) <= 1.2 + 1e-5
    with pytest.raises(ValueError, match="start_near"):
        train(RunConfig(train=TrainConfig(env_id="Pendulum-v1", method="extrinsic", num_objects=None, steps=10, start_near=0.5, out=str(tmp_path / "p"))))


def test_start_near_grow_widens_the_near_starts_to_the_whole_arena():
    env = gym.make("coil/StackingBox-v0", num_objects=3)
    corners = np.linalg.norm(np.array([3.0, 3.0]) - np.array([-3.0, -3.0]))  # the arena is [-3, 3]^2
    config = TrainConfig(start_near=1.0, start_near_distance=1.0, start_near_grow=1000)
    assert near_distance(config, env, 0) == pytest.approx(1.0)
    assert near_distance(config, env, 500) == pytest.approx(1.0 + 0.5 * (corners - 1.0))
    assert near_distance(config, env, 1000) == pytest.approx(corners)
    assert near_distance(config, env, 10**6) == pytest.approx(corners)
    fixed = TrainConfig(start_near=1.0, start_near_distance=1.0)
    assert near_distance(fixed, env, 10**6) == pytest.approx(1.0)


@pytest.mark.parametrize("priority", [0.0, 0.6])
def test_the_reward_model_learns_from_change_rich_batches_when_asked(tmp_path, monkeypatch, priority):
    calls = []
    sample = ReplayBuffer.sample

    def spy(self, batch_size, rng, relabel=0.0, changes=0.0, change_quantile=0.995):
        calls.append((changes, change_quantile))
        return sample(self, batch_size, rng, relabel, changes, change_quantile)

    monkeypatch.setattr(ReplayBuffer, "sample", spy)
    config = tiny(tmp_path / "run", steps=120)
    config = dataclasses.replace(config, reward=RewardConfig(change_batch=0.25, change_quantile=0.99), buffer=BufferConfig(priority=priority))
    train(config)
    updates = 120 - 60
    assert calls.count((0.25, 0.99)) == updates  # one change-rich batch for the model per update
    assert len(calls) == updates * (1 if priority > 0 else 2)  # and the critics' own (uniform) batch without priorities


def test_resume_continues_where_the_run_stopped(tmp_path):
    run = tmp_path / "run"
    train(tiny(run, steps=120, save_buffer=True))
    # the user extends the run: more steps in its config.json, then --resume
    config = json.loads((run / "config.json").read_text())
    config["train"]["steps"] = 240
    (run / "config.json").write_text(json.dumps(config))
    result = train(tiny(run), resume=True)
    assert result["step"] == 240
    assert [int(r["step"]) for r in metrics(run)] == [120, 240]
    state = load_checkpoint(run / CHECKPOINT)
    assert state["agent"]["updates"] == 240 - 60  # the update counter carried over
    saved = torch.load(run / BUFFER, weights_only=True)
    assert saved["size"] == 240 and saved["step"] == 240  # and so did the saved replay buffer


def test_a_prioritised_run_keeps_its_priorities_across_a_resume(tmp_path):
    run = tmp_path / "run"
    config = tiny(run, steps=120, save_buffer=True)
    config = dataclasses.replace(config, buffer=dataclasses.replace(config.buffer, priority=0.6))
    train(config)
    saved = torch.load(run / BUFFER, weights_only=True)
    priorities = saved["priorities"].numpy()
    assert priorities.shape == (120,) and len(np.unique(priorities)) > 10  # TD errors were written back
    loaded = coil.trainer.Run(read_config(run))
    loaded.load_buffer_state(saved)
    np.testing.assert_array_equal(loaded.buffer.priorities[:120], priorities)
    assert loaded.buffer.max_priority == saved["max_priority"]


def test_prioritised_replay_with_n_step_returns_is_a_clear_error(tmp_path):
    config = tiny(tmp_path / "run", steps=120)
    config = dataclasses.replace(config, sac=dataclasses.replace(config.sac, n_step=3), buffer=dataclasses.replace(config.buffer, priority=0.6))
    with pytest.raises(ValueError, match="1-step"):
        train(config)


def test_a_moved_run_directory_resumes_where_it_now_is(tmp_path):
    train(tiny(tmp_path / "old", steps=120))
    (tmp_path / "old").rename(tmp_path / "new")
    config = json.loads((tmp_path / "new" / "config.json").read_text())
    config["train"]["steps"] = 240
    (tmp_path / "new" / "config.json").write_text(json.dumps(config))
    assert train(tiny(tmp_path / "new"), resume=True)["out"] == str(tmp_path / "new")
    assert [int(r["step"]) for r in metrics(tmp_path / "new")] == [120, 240]
    assert not (tmp_path / "old").exists()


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
    config = json.loads((run / "config.json").read_text())
    config["train"]["steps"] = 240
    (run / "config.json").write_text(json.dumps(config))
    with caplog.at_level("WARNING", logger="coil.trainer"):
        train(tiny(run), resume=True)
    assert "refills from the current policy" in caplog.text
    assert torch.load(run / BUFFER, weights_only=True)["size"] == 120  # only what came after the resume


def test_an_evaluation_logged_after_the_last_checkpoint_is_redone_not_duplicated(tmp_path):
    run = tmp_path / "run"
    train(tiny(run, steps=120))
    with (run / "metrics.csv").open("a") as f:  # killed after logging step 240 but before its checkpoint
        f.write("240,0.5" + "," * (len(METRIC_COLUMNS) - 2) + "\n")
    config = json.loads((run / "config.json").read_text())
    config["train"]["steps"] = 240
    (run / "config.json").write_text(json.dumps(config))
    train(tiny(run), resume=True)
    assert [int(r["step"]) for r in metrics(run)] == [120, 240]
    assert metrics(run)[-1]["wall_s"] != ""  # the real evaluation, not the stale row (which had no wall time)


@pytest.mark.parametrize("method, relabels", [("coil-forward", True), ("coil-sf", True), ("rnd", True), ("sparse-gt", False), ("oracle", True)])
def test_goals_are_relabelled_only_where_the_reward_is_computed_from_the_batch_or_stored_for_every_goal(tmp_path, method, relabels):
    from coil.buffer import BufferConfig
    from coil.trainer import Run

    config = dataclasses.replace(tiny(tmp_path / method, method=method), buffer=BufferConfig(relabel=0.5))
    # Sparse-GT's stored reward belongs to the episode's goal: relabelling it would lie; the oracle stores every goal's
    assert Run(config).relabel == (0.5 if relabels else 0.0)


def test_the_oracle_needs_an_env_it_can_intervene_on(tmp_path):
    config = dataclasses.replace(tiny(tmp_path / "p", method="oracle"), train=TrainConfig(env_id="Pendulum-v1", method="oracle", out=str(tmp_path / "p")))
    with pytest.raises(ValueError, match="intervene"):
        train(config)
