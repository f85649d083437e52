#!/usr/bin/env python3
"""A short PPO run (stable-baselines3) on the coordination environment: does an agent learn
to commit to a coordination that completes, against waiting and a random policy?

    python scripts/ppo_baseline.py --out docs/img/ppo_curve.png   # docs/rl.md's run

Needs the ``rl`` and ``rl-train`` extras (``pip install 'platoonlc[rl,rl-train]'``). The
scenes are synthetic-0015, -0048 and -0188 of seed 0, where the paper's facilitator
completes among the default preset's human drivers and the passive baseline does not
(docs/results.md, Table 3); the curve is the mean return of the last episodes against the
training steps, beside the returns of three fixed policies on the same scenes (always
wait, facilitator:1 at once, passive at once). A decision every 2.5 s and a reward of
completion and time only (``--delay-weight 0``: the NPC-delay term is set by the scene,
not by the choice, and drowned the signal of the first run). Two environments side by
side, each in its own process, and a learning rate of 1e-3 (with one environment and
3e-4, 800 steps were 12 updates, too few for the policy to settle). One torch thread per
process, so that the run's time is the environments'. Writes the plot and, beside it, a
JSON file with every episode's return and the summary.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

from platoonlc.envs.core import RewardParams  # noqa: E402
from platoonlc.envs.gym_env import PlatoonLaneChangeEnv  # noqa: E402
from platoonlc.scenarios.synthetic import synthetic_scenes  # noqa: E402

SCENES = (15, 48, 188)


class Returns(BaseCallback):
    """Every finished episode's (training step, return)."""

    def __init__(self):
        super().__init__()
        self.points: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            ep = info.get("episode")
            if ep is not None:
                self.points.append((self.num_timesteps, float(ep["r"])))
        return True


def episode(env, scene: int, policy) -> tuple[float, list[int]]:
    """One episode on ``scene``, ``policy(obs)`` choosing each action: (return, actions)."""
    obs, _ = env.reset(options={"scene": scene})
    total, actions = 0.0, []
    while True:
        action = int(policy(obs))
        actions.append(action)
        obs, r, term, trunc, _ = env.step(action)
        total += r
        if term or trunc:
            return total, actions


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--decision-period", type=float, default=2.5, help="[s]")
    ap.add_argument("--delay-weight", type=float, default=0.0,
                    help="reward per vehicle-second of NPC delay (the environment's 0.01)")
    ap.add_argument("--n-steps", type=int, default=32,
                    help="PPO's rollout length per environment")
    ap.add_argument("--batch", type=int, default=32, help="PPO's minibatch size")
    ap.add_argument("--lr", type=float, default=1e-3, help="PPO's learning rate")
    ap.add_argument("--envs", type=int, default=2,
                    help="environments run side by side, each in its own process")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=int, default=20, help="episodes in the running mean")
    ap.add_argument("--out", type=Path, default=Path("docs/img/ppo_curve.png"))
    a = ap.parse_args()
    torch.set_num_threads(1)
    pool = synthetic_scenes(max(SCENES) + 1, 0)
    scenes = [pool[i] for i in SCENES]

    def make_env() -> Monitor:
        return Monitor(PlatoonLaneChangeEnv(scenes=scenes, decision_period=a.decision_period,
                                            reward=RewardParams(delay=a.delay_weight)))

    t0 = time.perf_counter()
    probe = make_env().unwrapped
    baselines = {name: float(np.mean([episode(probe, k, lambda _, a=act: a)[0]
                                      for k in range(len(scenes))]))
                 for name, act in (("always wait", 0), ("facilitator:1 at once", 2),
                                   ("passive at once", 1))}
    print(json.dumps({"baselines": baselines}), flush=True)
    vec = (SubprocVecEnv if a.envs > 1 else DummyVecEnv)([make_env] * a.envs)
    vec.seed(a.seed)
    model = PPO("MlpPolicy", vec, n_steps=a.n_steps, batch_size=a.batch, n_epochs=10,
                gamma=0.99, learning_rate=a.lr, seed=a.seed, verbose=0)
    cb = Returns()
    model.learn(total_timesteps=a.steps, callback=cb)
    wall = time.perf_counter() - t0
    greedy = [episode(probe, k, lambda obs: model.predict(obs, deterministic=True)[0])
              for k in range(len(scenes))]
    greedy_mean = float(np.mean([g for g, _ in greedy]))
    steps, rets = (np.array(x) for x in zip(*cb.points, strict=True))
    window = max(1, min(a.window, len(rets)))
    smooth = np.convolve(rets, np.ones(window) / window, mode="valid")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, rets, ".", alpha=0.35, label="PPO: each episode's return")
    ax.plot(steps[window - 1:], smooth, "-", label=f"PPO: mean of {window} episodes")
    for (name, v), style in zip(baselines.items(), (":", "--", "-."), strict=True):
        ax.axhline(v, ls=style, color="k", alpha=0.6, label=f"{name}: {v:.2f}")
    ax.axhline(greedy_mean, color="C2", lw=2, alpha=0.8,
               label=f"PPO after training, greedy: {greedy_mean:.2f}")
    ax.set_xlabel(f"training steps (decisions, {a.decision_period:g} s each)")
    ax.set_ylabel("episode return")
    ax.set_title(f"PPO on synthetic-{', -'.join(f'{i:04d}' for i in SCENES)} "
                 f"(seed {a.seed}, {a.steps} steps)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=120)
    first, last = float(np.mean(rets[:window])), float(np.mean(rets[-window:]))
    summary = {"episodes": int(len(rets)), "first_mean": round(first, 3),
               "last_mean": round(last, 3), "window": window, "baselines": baselines,
               "greedy": {f"synthetic-{SCENES[k]:04d}": {"return": round(g, 3),
                                                          "actions": acts}
                          for k, (g, acts) in enumerate(greedy)},
               "greedy_mean": round(greedy_mean, 3), "wall_s": round(wall, 1),
               "args": {k: str(v) for k, v in vars(a).items()},
               "curve": [[int(t), round(float(r), 4)] for t, r in zip(steps, rets, strict=True)]}
    a.out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "curve"}, indent=1))


if __name__ == "__main__":
    main()
