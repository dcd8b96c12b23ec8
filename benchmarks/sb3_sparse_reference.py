"""Reference: Stable-Baselines3 SAC (MLP 256x2, gamma 0.95) on Stacking Box with the sparse reward,
over a goal-ordered flat observation with egocentric x, y (the inputs of ``--net-encoder ordered``);
50 deterministic evaluation episodes every 5,000 steps, appended to CSV. Measured 2026-12-14 on 2
objects: seed 0 0.66 at 45k, seed 1 0.02 at 50k.

    python benchmarks/sb3_sparse_reference.py NUM_OBJECTS STEPS OUT.csv [SEED]
"""
import sys, time
import numpy as np, gymnasium as gym, torch
import coil.envs  # noqa
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

N = int(sys.argv[1]); STEPS = int(sys.argv[2]); OUT = sys.argv[3]; SEED = int(sys.argv[4]) if len(sys.argv) > 4 else 0
torch.set_num_threads(1)

class Flat(gym.ObservationWrapper):
    def __init__(self, env):
        super().__init__(env)
        n, d = env.observation_space["objects"].shape
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n * (d + 2) + 3,), np.float32)
    def observation(self, obs):
        a, b = (int(g) for g in obs["goal"])
        order = [a, b] + [i for i in range(len(obs["objects"])) if i not in (a, b)]
        o = obs["objects"][order]
        rel = o[:, :2] - obs["agent"][None, :2]
        return np.concatenate([np.concatenate([o, rel], 1).ravel(), obs["agent"]]).astype(np.float32)

def make():
    return Flat(gym.make("coil/StackingBox-v0", num_objects=N))

env, eval_env = make(), make()

def evaluate(model, episodes=50):
    succ = 0
    for k in range(episodes):
        o, _ = eval_env.reset(seed=10000 + k); done = hit = False
        while not done:
            o, r, te, tr, info = eval_env.step(model.predict(o, deterministic=True)[0])
            hit |= info["is_success"]; done = te or tr
        succ += hit
    return succ / episodes

class Eval(BaseCallback):
    def __init__(self): super().__init__(); self.t0 = time.time()
    def _on_step(self):
        if self.num_timesteps % 5000 == 0:
            s = evaluate(self.model)
            with open(OUT, "a") as f: f.write(f"{self.num_timesteps},{s},{time.time()-self.t0:.0f}\n")
        return True

open(OUT, "w").write("step,success,wall\n")
model = SAC("MlpPolicy", env, gamma=0.95, learning_starts=1000, batch_size=256, seed=SEED, verbose=0, device="cpu")
model.learn(STEPS, callback=Eval())
