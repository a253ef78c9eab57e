"""Deep RL on armtwin/Reach-v0 with stable-baselines3: PPO or DQN, with settings that work.

    pip install stable-baselines3        # pulls torch; on a machine without a GPU install torch's CPU build first
    python examples/sb3_reach.py                              # PPO on makeblock-rrp, 100k steps
    python examples/sb3_reach.py --algo dqn
    python examples/sb3_reach.py --robot hebi-rrr --seed 2 --save ppo-hebi.zip

SB3's default PPO (one env, 2048-step rollouts) and DQN learn nothing here in 50k steps (0 %
success on both robots). What works (benchmarks/bench_gym.py, docs/planning.md):

- the env: ``observation="joints"`` (normalised joints, TCP and goal: 9 floats), ``reward="dense"``
  (potential-shaped by the collision-free route still to go: the same optimal policies as the
  sparse reward), the learner's discount passed to the env as ``gamma`` (the shaping keeps the
  optimal policies only for that discount), and ``solvable=True`` (starts that can reach the goal);
- PPO: rl-zoo's settings for small discrete tasks (8 envs, 32-step rollouts, batch 256, 20
  epochs, GAE lambda 0.8, learning rate 1e-3) and an entropy bonus of 0.01 (without it the policy
  settles on a safe parking spot early); gamma 0.99;
- DQN: gamma 0.9 (its action gaps shrink with 1 - gamma), learning rate 1e-3, a 50k buffer, 1000
  steps before learning and between target updates, 30 % of the budget exploring, two layers
  of 256.

The script trains on ``--steps`` environment steps (one torch thread), then runs the learned
policy greedily on ``--episodes`` seeded episodes (seeds 10000 + i, solvable starts) next to the
exact planner on the same episodes, and prints the success rate and the mean steps to the goal.

Measured with this script (100k steps, 16 bins, default goals, 200 seeded episodes from solvable
starts; stable-baselines3 2.9.2, torch 2.13 CPU, one torch thread, 2 busy shared cores; success
as a fraction of the episodes, the planner reaches the goal in all of them):

    robot          algo  seed 0  seed 1  seed 2  mean steps to the goal (planner 8.8 / 14.1)
    makeblock-rrp  ppo   0.93    0.87    0.82    11.5, 11.4, 12.3
    hebi-rrr       ppo   0.84    0.00    0.06    14.0, -, 7.8
    makeblock-rrp  dqn   0.82    0.91    0.95    8.7, 9.1, 9.5

The outcome depends on the training seed at this budget (hebi-rrr's seeds 1 and 2 rarely
reach the goal): try more steps (``--steps 200000``) or another seed. ``--save FILE.zip`` keeps the
model (``stable_baselines3.PPO.load(FILE)``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import armtwin  # noqa: F401  (registers armtwin/Reach-v0)

ENV_ID = "armtwin/Reach-v0"


def settings(algo: str) -> tuple[int, float, dict[str, Any]]:
    """(parallel envs, discount, hyperparameters) of ``algo`` ("ppo" or "dqn")."""
    if algo == "ppo":
        return 8, 0.99, {"n_steps": 32, "batch_size": 256, "gae_lambda": 0.8, "n_epochs": 20,
                         "learning_rate": 1e-3, "ent_coef": 0.01}
    return 1, 0.9, {"learning_rate": 1e-3, "buffer_size": 50_000, "learning_starts": 1000,
                    "target_update_interval": 1000, "exploration_fraction": 0.3,
                    "policy_kwargs": {"net_arch": [256, 256]}}


def env_kwargs(robot: str, bins: int, gamma: float) -> dict[str, Any]:
    """The environment's keywords: what a function approximator needs (see the docstring)."""
    return {"robot": robot, "bins": bins, "observation": "joints", "reward": "dense", "gamma": gamma,
            "solvable": True}


def train(robot: str, algo: str, steps: int, seed: int, bins: int = 16) -> Any:
    """A stable-baselines3 model of ``algo`` trained ``steps`` environment steps on Reach."""
    import stable_baselines3 as sb3  # pyright: ignore[reportMissingImports]
    import torch  # pyright: ignore[reportMissingImports]
    from stable_baselines3.common.env_util import make_vec_env  # pyright: ignore[reportMissingImports]

    torch.set_num_threads(1)          # small networks: one thread is faster than two on 2 cores
    n_envs, gamma, hp = settings(algo)
    venv = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs(robot, bins, gamma))
    cls = sb3.PPO if algo == "ppo" else sb3.DQN
    model = cls("MlpPolicy", venv, gamma=gamma, seed=seed, verbose=0, device="cpu", **hp)
    model.learn(total_timesteps=steps)
    venv.close()
    return model


def evaluate(model: Any, robot: str, algo: str, episodes: int, bins: int = 16) -> dict[str, Any]:
    """Greedy episodes of ``model`` and of the exact planner on the same seeded starts."""
    from armtwin.rl import shortest_path

    env: Any = gym.make(ENV_ID, **env_kwargs(robot, bins, settings(algo)[1]))
    plan = shortest_path(*env.unwrapped.transition_arrays())
    runs: dict[str, list[int | None]] = {"model": [], "planner": []}
    for i in range(episodes):
        for who, act in (("model", lambda obs, info: int(model.predict(obs, deterministic=True)[0])),
                         ("planner", lambda obs, info: int(plan.policy[info["state"]]))):
            obs, info = env.reset(seed=10_000 + i)
            steps = None
            for t in range(1, 10_000):
                obs, _, terminated, truncated, info = env.step(act(obs, info))
                if terminated or truncated:
                    steps = t if info["is_success"] else None
                    break
            runs[who].append(steps)
    env.close()

    def summary(steps):
        done = [s for s in steps if s is not None]
        return {"success": len(done) / len(steps), "mean_steps": float(np.mean(done)) if done else None}

    return {"model": summary(runs["model"]), "planner": summary(runs["planner"]), "episodes": episodes}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--robot", default="makeblock-rrp", help="built-in robot or TOML (default makeblock-rrp)")
    ap.add_argument("--algo", choices=("ppo", "dqn"), default="ppo", help="the learner (default ppo)")
    ap.add_argument("--steps", type=int, default=100_000, help="training steps (default 100000)")
    ap.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    ap.add_argument("--bins", type=int, default=16, help="grid bins per joint (default 16)")
    ap.add_argument("--episodes", type=int, default=200, help="evaluation episodes (default 200)")
    ap.add_argument("--save", metavar="FILE.zip", help="save the trained model (an existing file is kept)")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.episodes < 1 or args.bins < 2:
        ap.error("--steps and --episodes must be >= 1 and --bins >= 2")
    try:
        import stable_baselines3  # noqa: F401  # pyright: ignore[reportMissingImports]
    except ImportError:
        print("error: stable-baselines3 is not installed; install it with: pip install stable-baselines3",
              file=sys.stderr)
        return 2
    if args.save:
        from armtwin.errors import ArmtwinError
        from armtwin.io import check_output_path

        try:
            check_output_path(args.save, what="model file")
        except ArmtwinError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    model = train(args.robot, args.algo, args.steps, args.seed, args.bins)
    seconds = time.perf_counter() - t0
    res = evaluate(model, args.robot, args.algo, args.episodes, args.bins)
    m, p = res["model"], res["planner"]

    def steps(d):
        return "-" if d["mean_steps"] is None else f"{d['mean_steps']:.1f}"

    print(f"{args.algo} on {ENV_ID} ({args.robot}, {args.bins} bins), seed {args.seed}, {args.steps} steps in "
          f"{seconds:.0f} s: success {m['success']:.2f} of {args.episodes} seeded episodes (planner "
          f"{p['success']:.2f}), mean steps to the goal {steps(m)} (planner {steps(p)})")
    if args.save:
        tmp = args.save + ".part.zip"
        model.save(tmp)
        os.replace(tmp, args.save)
        print(f"wrote {args.save}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
