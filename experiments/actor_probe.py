"""Diagnostic (issue 30): at the park points beside A, why does the actor not take the action its
critic ranks higher?

``park_probe.py`` found that with the heads split by holding the critic ranks stepping in above
the policy's own action at most park points (59 of 88), and the policy still parks. SAC's actor
does not maximise Q(s, a) at its mean action: it minimises its loss at s,
L(mu, sigma) = E_u[alpha log pi(tanh u) - Q(s, tanh u)], u ~ N(mu, sigma), so a narrow peak of Q
counts only as much as a Gaussian of the policy's width finds it, and the entropy term pays
against actions at the edge of [-1, 1] (the tanh Jacobian), where a full-speed step in lies. This
plays the run's deterministic policy on the campaign report's fresh episodes (as
``park_probe.py``), and at each park point s where A is clear (a park with a box on A is another
failure: the grab takes the box on top; ``failures.py``'s "A under a box") (and, as a control, at the approach states of the
successful episodes) it reads:

- **the actor**: its mean action and its sigma (pre-tanh);
- **the critic's landscape** (the twin heads combined as SAC does): Q on a grid of velocities,
  the grab on, its best cell against Q of the policy's mean action; and gradient ascent on
  Q(s, a) alone from the mean action: does it climb to the grid's best, or stop on a local peak?
- **the actor's loss at s alone**, minimised over (mu, log sigma) by Adam with common random
  numbers, from the actor's own output and from the step-in action (with the actor's sigma): how
  far the first moves the mean action, whether it ends stepping in (speed above 0.5 and within
  45 degrees of A's direction), and which of the two optima has the lower loss.

If the loss at s, started from the actor's output, moves the mean into a step in, the actor is
not at its own optimum at the parks (its network or its training lags the critic there); if it
stays while the optimum from the step in is lower, the loss has two basins and the Gaussian sits
in the wrong one; if the step in's optimum is higher, the loss itself prefers parking (the peak is
too narrow for the policy's width, or the entropy term outweighs it).

``--rerank K`` instead plays the fresh episodes with the agent acting by its critic: at every
step, of its mean action and K proposals from its Gaussian, the one with the highest Q, the
proposals sampled afresh at every step or the same K standard-normal draws every step (then the
pick is a deterministic policy, as the mean action is). If that succeeds more often than the
mean action, the critic knows better than the actor over whole episodes, not only at the parks.

``--burials`` reads the critic where the deterministic policy buries A: holding nothing, it grabs a
box, and that box lands on A in the same step (the env's stacking rule), after which every grab
takes the box on top. Q of the policy's action against the same action with the grab off: if the
critic prefers the grab on, it does not see the burial coming; and V of the buried state against
V of the state the grab-off step leads to: whether it values the burial's outcome rightly. Usage (records go to ``experiments/results/actor_probe/``)::

    python experiments/actor_probe.py RUN_DIR [RUN_DIR ...] [--episodes 200]
    python experiments/actor_probe.py RUN_DIR [RUN_DIR ...] --rerank 16 [--classes]
    python experiments/actor_probe.py RUN_DIR [RUN_DIR ...] --burials
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from coil.nets import LOG_STD_MAX, LOG_STD_MIN, squashed_gaussian_log_prob
from coil.sac import twin_mean
from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import eval_envs, evaluate, load_agent, make_env
from failures import classify
from park_probe import PARKED, approach_state, rollout, step_in_action

OUT = Path(__file__).resolve().parent / "results" / "actor_probe"
GRID = np.linspace(-1.0, 1.0, 21)  # velocity cells in the policy's unit action
SAMPLES, STEPS, LR = 256, 200, 0.05  # the actor's loss at one state: Monte Carlo draws, Adam steps and rate
STEPS_IN_SPEED, STEPS_IN_COS = 0.5, float(np.cos(np.pi / 4))


def critic_q(agent, obs_t, action: torch.Tensor) -> torch.Tensor:
    """Q(s, a) for one state ``obs_t`` (a batch of 1) and unit actions (K, A): (K,)."""
    k = action.shape[0]
    rep = type(obs_t)(*(x.expand(k, *x.shape[1:]) for x in obs_t))
    return twin_mean(*agent.critic(rep, action))


def landscape(agent, obs_t, grab: float) -> tuple[float, np.ndarray]:
    """The best Q over the velocity grid with the grab at ``grab``, and its unit action."""
    vx, vy = np.meshgrid(GRID, GRID, indexing="ij")
    cells = np.stack([vx.ravel(), vy.ravel(), np.full(vx.size, grab)], axis=1).astype(np.float32)
    with torch.no_grad():
        q = critic_q(agent, obs_t, torch.as_tensor(cells, device=agent.device)).cpu().numpy()
    return float(q.max()), cells[int(q.argmax())]


def pre_tanh(unit_action: np.ndarray) -> np.ndarray:
    """The pre-tanh value of a unit action, its components kept off +-1."""
    return np.arctanh(np.clip(unit_action, -0.995, 0.995))


def q_ascent(agent, obs_t, start: np.ndarray) -> tuple[float, np.ndarray]:
    """Adam ascent on Q(s, tanh z) from the unit action ``start`` (velocity and grab): the peak it
    reaches and its action."""
    z = torch.tensor(pre_tanh(start), device=agent.device, requires_grad=True)
    opt = torch.optim.Adam([z], lr=LR)
    for _ in range(STEPS):
        opt.zero_grad()
        (-critic_q(agent, obs_t, torch.tanh(z)[None])).sum().backward()
        opt.step()
    with torch.no_grad():
        action = torch.tanh(z)
        return float(critic_q(agent, obs_t, action[None])[0]), action.cpu().numpy()


def actor_loss_optimum(agent, obs_t, mu0: np.ndarray, log_std0: np.ndarray, eps: torch.Tensor) -> tuple[float, float, np.ndarray]:
    """The actor's loss at s, E[alpha log pi - Q], at (mu0, log_std0) and after Adam on (mu, log
    sigma) alone, with the draws ``eps`` (K, A) fixed: (loss before, loss after, the mean action
    tanh(mu) after)."""
    mu = torch.tensor(mu0, device=agent.device, requires_grad=True)
    log_std = torch.tensor(log_std0, device=agent.device, requires_grad=True)
    alpha = agent.alpha

    def loss() -> torch.Tensor:
        ls = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        u = mu + ls.exp() * eps  # (K, A)
        logp = squashed_gaussian_log_prob(u, mu.expand_as(u), ls.expand_as(u))
        return (alpha * logp - critic_q(agent, obs_t, torch.tanh(u))).mean()

    with torch.no_grad():
        before = float(loss())
    opt = torch.optim.Adam([mu, log_std], lr=LR)
    for _ in range(STEPS):
        opt.zero_grad()
        loss().backward()
        opt.step()
    with torch.no_grad():
        return before, float(loss()), torch.tanh(mu).cpu().numpy()


def steps_in(action: np.ndarray, to_a: np.ndarray) -> bool:
    """Whether a unit action moves at more than half speed within 45 degrees of the direction
    ``to_a`` (A's, or B's for "toward B")."""
    v = action[:2]
    speed = float(np.linalg.norm(v))
    return speed > STEPS_IN_SPEED and float(v @ to_a) / (speed * float(np.linalg.norm(to_a)) + 1e-9) > STEPS_IN_COS


def probe_state(agent, obs: dict) -> dict:
    """Every reading above at one observation."""
    a = int(obs["goal"][0])
    obs_t = agent.obs_to_tensors([obs])
    to_a, to_b = (obs["objects"][i, :2] - obs["agent"][:2] for i in obs["goal"])
    step_in = agent.to_unit_action(torch.as_tensor(step_in_action(obs, a), device=agent.device))  # (A,)
    with torch.no_grad():
        mu, log_std = (x[0].cpu().numpy() for x in agent.actor.distribution(obs_t))
        mean_and_in = torch.stack([torch.tanh(torch.as_tensor(mu, device=agent.device)), step_in])  # (2, A)
        q_mean, q_in = critic_q(agent, obs_t, mean_and_in).tolist()
    mean, step_in = mean_and_in.cpu().numpy()
    q_grid, best = landscape(agent, obs_t, 1.0)
    q_peak, peak = q_ascent(agent, obs_t, mean)
    eps = torch.randn((SAMPLES, len(mu)), generator=torch.Generator().manual_seed(0)).to(agent.device)
    loss_actor, loss_from_actor, mean_after = actor_loss_optimum(agent, obs_t, mu, log_std, eps)
    _, loss_from_in, _ = actor_loss_optimum(agent, obs_t, pre_tanh(step_in), log_std, eps)
    return {
        "mean_action": mean.round(3).tolist(), "sigma": np.exp(log_std).round(3).tolist(), "mean_steps_in": steps_in(mean, to_a),
        "q_mean": q_mean, "q_step_in": q_in, "q_grid_best": q_grid, "grid_best": best.round(3).tolist(),
        "grid_best_steps_in": steps_in(best, to_a), "grid_best_toward_b": steps_in(best, to_b), "mean_toward_b": steps_in(mean, to_b),
        "q_ascent_peak": q_peak, "ascent_moves": float(np.linalg.norm(peak[:2] - mean[:2])), "ascent_steps_in": steps_in(peak, to_a),
        "loss_actor": loss_actor, "loss_optimum_from_actor": loss_from_actor, "loss_optimum_from_step_in": loss_from_in,
        "optimum_moves": float(np.linalg.norm(mean_after[:2] - mean[:2])), "optimum_steps_in": steps_in(mean_after, to_a),
    }  # fmt: skip


def probe(run_dir: Path, episodes: int) -> dict:
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    agent.critic.requires_grad_(False)
    play = make_env(config.train)
    parks, approaches, covered = [], [], 0
    for k in range(episodes):
        seed = FRESH_SEED + k
        episode = classify(agent, play, seed)
        covered += episode["kind"] == PARKED and episode["covered"]
        if episode["kind"] == PARKED and not episode["covered"]:
            parks.append({"seed": seed, **probe_state(agent, play.unwrapped._observation())})
        elif episode["kind"] == "success" and (obs := approach_state(agent, play, seed)) is not None:
            approaches.append({"seed": seed, **probe_state(agent, obs)})
    return {"run": str(run_dir), "step": step, "episodes": episodes, "first_seed": FRESH_SEED, "alpha": float(agent.alpha),
            "parked_under_a_box": covered, "parks": summary(parks), "approaches": summary(approaches), "park_states": parks, "approach_states": approaches}  # fmt: skip


class Reranked:
    """``agent`` acting by its critic: of its mean action and ``k`` proposals from its Gaussian, the
    one with the highest Q. The proposals are fresh samples at every step, or, with ``fixed``, the
    same ``k`` standard-normal draws at every step (u = mu + sigma eps_j): then the pick is a
    deterministic function of the state, as the mean action is."""

    def __init__(self, agent, k: int, fixed: bool = False):
        self.agent, self.k = agent, k
        self.eps = torch.randn((k, agent.action_dim), generator=torch.Generator().manual_seed(0)).to(agent.device) if fixed else None

    @torch.no_grad()
    def act_batch(self, observations: list, deterministic: bool = True) -> np.ndarray:
        agent, n, k = self.agent, len(observations), self.k
        obs = agent.obs_to_tensors(observations)
        mu, log_std = agent.actor.distribution(obs)  # (n, A) each
        eps = torch.randn((n, k, mu.shape[1]), generator=agent.generator, device=mu.device) if self.eps is None else self.eps.expand(n, k, -1)
        u = torch.cat([mu[:, None], mu[:, None] + log_std.exp()[:, None] * eps], dim=1)  # (n, k + 1, A)
        candidates = torch.tanh(u)
        q = twin_mean(*agent.critic(type(obs)(*(x.repeat_interleave(k + 1, 0) for x in obs)), candidates.flatten(0, 1))).view(n, k + 1)
        best = candidates[torch.arange(n), q.argmax(dim=1)]  # (n, A)
        return (best * agent.action_scale + agent.action_bias).cpu().numpy()

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        return self.act_batch([obs])[0]


def rerank(run_dir: Path, episodes: int, k: int, classes: bool = False) -> dict:
    """Fresh-episode success of the mean action and of the critic's pick of it and ``k`` proposals,
    sampled afresh or fixed (:class:`Reranked`); with ``classes``, also how the mean action and the
    fixed pick fail (``failures.py``'s classes, a box on A marked)."""
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    envs = eval_envs(config.train, episodes)
    policies = {"mean": agent, "critic_pick_sampled": Reranked(agent, k), "critic_pick_fixed": Reranked(agent, k, fixed=True)}
    rates = {name: evaluate(policy, envs, episodes, seed=FRESH_SEED)["success_rate"] for name, policy in policies.items()}
    if classes:  # how the mean action and the fixed pick fail, as failures.py sorts episodes
        play = make_env(config.train)
        for name in ("mean", "critic_pick_fixed"):
            rows = [classify(policies[name], play, FRESH_SEED + i) for i in range(episodes)]
            rates[f"{name}_classes"] = dict(Counter(r["kind"] + (", A under a box" if r["covered"] else "") for r in rows))
    return {"run": str(run_dir), "step": step, "episodes": episodes, "first_seed": FRESH_SEED, "candidates": k + 1, **rates}


def burials(run_dir: Path, episodes: int) -> dict:
    """At the step where the deterministic policy buries A (holding nothing, it grabs a box and that
    box lands on A in the same step, rule 5 of the env; the first burial per episode): the critic's
    Q of its action against the same action with the grab off, its V (Q of the mean action) of the
    buried state against that of the state the grab-off step leads to (simulated from a snapshot),
    and whether the policy then succeeds from each (``park_probe.rollout``). Written to ``OUT``."""
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    env, sim, rows = make_env(config.train), make_env(config.train), []

    def value(obs: dict) -> float:
        with torch.no_grad():
            obs_t = agent.obs_to_tensors([obs])
            return float(critic_q(agent, obs_t, agent.actor(obs_t, deterministic=True)[0])[0])

    succeeds = lambda seed, state: rollout(agent, sim, state, seed, "policy")[0]  # noqa: E731

    for k in range(episodes):
        seed = FRESH_SEED + k
        obs, info = env.reset(seed=seed)
        a, done = int(obs["goal"][0]), False
        while not done:
            action, before, held = agent.act(obs, deterministic=True), info["support"].copy(), int(info.get("held", -1))
            previous, state = obs, env.unwrapped.get_state()
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            landed = [j for j in range(len(before)) if j != a and info["support"][j] == a and before[j] != a]
            if landed and held < 0:
                off = action.copy()
                off[-1] = -1.0  # the grab off
                units = agent.to_unit_action(torch.as_tensor(np.stack([action, off]), device=agent.device))
                with torch.no_grad():
                    q_on, q_off = critic_q(agent, agent.obs_to_tensors([previous]), units).tolist()
                sim.reset(seed=seed)
                sim.unwrapped.set_state(state)
                obs_off, *_ = sim.step(off)
                off_state = sim.unwrapped.get_state()
                rows.append({"seed": seed, "box": landed[0], "is_b": landed[0] == int(previous["goal"][1]), "grab": float(action[-1]), "q_grab": q_on, "q_grab_off": q_off,
                             "v_buried": value(obs), "v_grab_off": value(obs_off), "succeeds_buried": succeeds(seed, env.unwrapped.get_state()), "succeeds_grab_off": succeeds(seed, off_state)})  # fmt: skip
                break
    record = {"run": str(run_dir), "step": step, "episodes": episodes, "first_seed": FRESH_SEED, "burials": len(rows),
            "critic_prefers_grab_off": sum(r["q_grab_off"] > r["q_grab"] for r in rows), "v_buried_lower": sum(r["v_buried"] < r["v_grab_off"] for r in rows),
            "v_buried_relative": round(float(np.median([(r["v_buried"] - r["v_grab_off"]) / abs(r["v_grab_off"]) for r in rows])), 3) if rows else None,
            "succeeds_buried": sum(r["succeeds_buried"] for r in rows), "succeeds_grab_off": sum(r["succeeds_grab_off"] for r in rows), "rows": rows}  # fmt: skip
    (OUT / f"burials-{run_dir.parent.name}-{run_dir.name}.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


BURIALS_HEADER = "| run | episodes that bury A | Q: the grab off preferred | V of the buried state below V after the grab off (median, relative) | the policy succeeds from: buried / grab off |\n|---|---|---|---|---|"


def burials_row(run_dir: Path, r: dict) -> str:
    """:func:`burials`' record as a row under ``BURIALS_HEADER``."""
    return f"| {run_dir.name} | {r['burials']} | {r['critic_prefers_grab_off']} | {r['v_buried_lower']} ({r['v_buried_relative']}) | {r['succeeds_buried']} / {r['succeeds_grab_off']} |"


def summary(rows: list[dict]) -> dict:
    """Counts and medians over the probed states (see the module's docstring)."""
    if not rows:
        return {"states": 0}
    count = lambda f: sum(bool(f(r)) for r in rows)  # noqa: E731
    median = lambda f: round(float(statistics.median(f(r) for r in rows)), 3)  # noqa: E731
    return {
        "states": len(rows),
        "sigma_velocity": median(lambda r: float(np.mean(r["sigma"][:2]))),
        "mean_speed": median(lambda r: float(np.linalg.norm(r["mean_action"][:2]))),
        "mean_steps_in": count(lambda r: r["mean_steps_in"]),
        "mean_toward_b": count(lambda r: r["mean_toward_b"]),
        "step_in_above_mean": count(lambda r: r["q_step_in"] > r["q_mean"]),
        "grid_best_steps_in": count(lambda r: r["grid_best_steps_in"]),
        "grid_best_toward_b": count(lambda r: r["grid_best_toward_b"]),
        "grid_gain": median(lambda r: (r["q_grid_best"] - r["q_mean"]) / max(abs(r["q_mean"]), 1e-6)),
        "ascent_stops_short": count(lambda r: r["q_ascent_peak"] < r["q_grid_best"] - 0.01 * abs(r["q_grid_best"])),
        "ascent_steps_in": count(lambda r: r["ascent_steps_in"]),
        "optimum_steps_in": count(lambda r: r["optimum_steps_in"]),
        "optimum_moves": median(lambda r: r["optimum_moves"]),
        "loss_drop": median(lambda r: (r["loss_actor"] - r["loss_optimum_from_actor"]) / max(abs(r["loss_actor"]), 1e-6)),
        "step_in_basin_lower": count(lambda r: r["loss_optimum_from_step_in"] < r["loss_optimum_from_actor"] - 1e-3 * abs(r["loss_optimum_from_actor"])),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--episodes", type=int, default=FRESH_EPISODES)
    parser.add_argument("--rerank", type=int, default=None, metavar="K", help="play the fresh episodes acting by the critic's pick of the mean and K proposals")
    parser.add_argument("--burials", action="store_true", help="the critic at the steps where the policy buries A under a box it grabbed")
    parser.add_argument("--classes", action="store_true", help="with --rerank: also sort the episodes of the mean action and of the fixed pick by how they fail")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    if args.burials:
        print(BURIALS_HEADER)
        for run in args.runs:
            print(burials_row(run, burials(run, args.episodes)), flush=True)
        return
    if args.rerank is not None:
        print(f"| run | mean action | critic's pick of {args.rerank + 1}: sampled / fixed proposals |\n|---|---|---|")
        for run in args.runs:
            result = rerank(run, args.episodes, args.rerank, args.classes)
            (OUT / f"rerank-{args.rerank}-{run.parent.name}-{run.name}.json").write_text(json.dumps(result, indent=1) + "\n")
            print(f"| {run.name} | {result['mean']:.3f} | {result['critic_pick_sampled']:.3f} / {result['critic_pick_fixed']:.3f} |", flush=True)
        return
    keys = ("states", "sigma_velocity", "mean_speed", "mean_steps_in", "mean_toward_b", "step_in_above_mean", "grid_best_steps_in", "grid_best_toward_b", "grid_gain", "ascent_stops_short", "ascent_steps_in", "optimum_steps_in", "optimum_moves", "loss_drop", "step_in_basin_lower")
    print("| run | where | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for run in args.runs:
        result = probe(run, args.episodes)
        (OUT / f"{run.parent.name}-{run.name}.json").write_text(json.dumps(result, indent=1) + "\n")
        for where in ("parks", "approaches"):
            s = result[where]
            print(f"| {run.name} | {where} | " + " | ".join(str(s.get(k, "-")) for k in keys) + " |", flush=True)


if __name__ == "__main__":
    main()
