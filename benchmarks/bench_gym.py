"""How well do learners do on the Gymnasium environments, against the planner's exact policy?

For one robot and task, every policy is evaluated on the same seeded episodes (``reset(seed=
base + i)``: the start is drawn the same way in every observation and reward mode) and reported
as its success rate, the ratio of that rate to the planner's (the baseline of this run), and the
mean steps to the goal over its successful episodes (with the planner's mean over the same
episodes as the ratio's denominator):

- ``random``: uniform random actions;
- ``q-learning``: tabular Q-learning on ``observation="index"`` (numpy, epsilon-greedy), for a
  fixed number of episodes;
- ``planner``: ``armtwin.rl.planners.shortest_path`` on ``env.unwrapped.transition_arrays()``;
- ``dqn`` and ``ppo`` (only when stable-baselines3 is importable; it is not a dependency of
  armtwin, it pulls torch): trained on ``observation="joints"``, ``reward="dense"`` for a fixed
  budget of steps, one torch thread, the settings and discounts of ``_sb3_configs`` (env and
  learner share the discount, so the shaping keeps the optimal policies), one row per
  training seed (``--sb3-seeds``, default 3: at 10^5 steps the outcome varies by seed).

    python benchmarks/bench_gym.py --quick
    python benchmarks/bench_gym.py --robot makeblock-rrp --task pickplace --sb3-steps 200000
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import armtwin  # noqa: F401  (registers the environments)
from armtwin.rl.planners import shortest_path

IDS = {"reach": "armtwin/Reach-v0", "pickplace": "armtwin/PickPlace-v0"}


def _sb3_configs():
    """(name, algorithm, parallel envs, discount, hyperparameters). PPO: rl-zoo's settings for
    small discrete tasks (as for CartPole: 8 envs, short rollouts, many epochs; SB3's defaults,
    one env and 2048-step rollouts, make only a few dozen updates in 10^5 steps) and an entropy
    bonus of 0.01 (without it the policy settles on a safe parking spot early). DQN: a
    discount of 0.9 (env and learner), as its action gaps shrink with ``1 - gamma`` (the sparse
    optimal policies, shortest paths, do not depend on it)."""
    import stable_baselines3 as sb3  # pyright: ignore[reportMissingImports]

    return (
        ("dqn", sb3.DQN, 1, 0.9, {"learning_rate": 1e-3, "buffer_size": 50_000, "learning_starts": 1000,
                                  "target_update_interval": 1000, "exploration_fraction": 0.3,
                                  "policy_kwargs": {"net_arch": [256, 256]}}),
        ("ppo", sb3.PPO, 8, 0.99, {"n_steps": 32, "batch_size": 256, "gae_lambda": 0.8, "n_epochs": 20,
                                   "learning_rate": 1e-3, "ent_coef": 0.01}),
    )


def evaluate(env, act, seeds) -> list[int | None]:
    """Steps to the goal per seeded episode (None: collision or time limit)."""
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        steps = None
        for t in range(1, 100_000):
            obs, _, term, trunc, info = env.step(act(obs, info))
            if term or trunc:
                steps = t if info["is_success"] else None
                break
        out.append(steps)
    return out


def q_learning(env, episodes: int, gamma: float, seed: int = 0, alpha: float = 0.5, eps: float = 0.2):
    """Tabular Q-learning (FrozenLake style) on an ``observation="index"`` env; returns Q."""
    rng = np.random.default_rng(seed)
    Q = np.zeros((env.observation_space.n, env.action_space.n))
    for ep in range(episodes):
        s, _ = env.reset(seed=seed * 1_000_003 + ep)
        while True:
            a = int(rng.integers(6)) if rng.random() < eps else int(np.argmax(Q[s] + 1e-9 * rng.random(6)))
            s2, r, term, trunc, _ = env.step(a)
            Q[s, a] += alpha * (r + (0.0 if term else gamma * Q[s2].max()) - Q[s, a])
            s = s2
            if term or trunc:
                break
    return Q


def row(name, steps, planner_steps, extra=""):
    ok = [s is not None for s in steps]
    rate = float(np.mean(ok))
    p_rate = float(np.mean([s is not None for s in planner_steps]))
    both = [(s, p) for s, p in zip(steps, planner_steps) if s is not None and p is not None]
    mean = np.mean([s for s in steps if s is not None]) if any(ok) else float("nan")
    ratio = (np.mean([s for s, _ in both]) / np.mean([p for _, p in both])) if both else float("nan")
    print(f"{name:<14} {rate:8.3f} {rate / p_rate if p_rate else float('nan'):10.3f} {mean:10.1f} {ratio:11.2f}  {extra}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--robot", default="hebi-rrr")
    ap.add_argument("--task", choices=sorted(IDS), default="reach")
    ap.add_argument("--bins", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=200, help="evaluation episodes per policy")
    ap.add_argument("--q-episodes", type=int, default=3000, help="training episodes of tabular Q-learning")
    ap.add_argument("--sb3-steps", type=int, default=100_000, help="training steps of DQN and PPO")
    ap.add_argument("--sb3-seeds", type=int, default=3, help="training seeds per SB3 algorithm (one row each)")
    ap.add_argument("--sb3-observation", default="joints", help="observation mode for DQN and PPO")
    ap.add_argument("--sb3-reward", default="dense", help="reward mode for DQN and PPO")
    ap.add_argument("--shaping", type=float, default=None, help="dense reward weight per metre (default: the family's)")
    ap.add_argument("--distance", choices=("route", "straight"), default="route", help="dense reward's distance to go")
    ap.add_argument("--quick", action="store_true",
                    help="12 bins, 100 episodes, 1500 Q-learning episodes, 30k SB3 steps, one SB3 seed")
    args = ap.parse_args(argv)
    if args.quick:
        args.bins, args.episodes, args.q_episodes, args.sb3_steps, args.sb3_seeds = 12, 100, 1500, 30_000, 1
    env_id = IDS[args.task]
    kw = {"robot": args.robot, "bins": args.bins}
    seeds = 10_000 + np.arange(args.episodes)

    env: Any = gym.make(env_id, **kw)
    base = env.unwrapped
    gamma = base.gamma
    print(f"{env_id} {args.robot}, {args.bins} bins/joint ({base.n_states} states), "
          f"max {env.spec.max_episode_steps} steps, gamma {gamma}, {args.episodes} seeded episodes")
    print(f"{'policy':<14} {'success':>8} {'/planner':>10} {'steps':>10} {'/planner':>11}  training")

    plan = shortest_path(*base.transition_arrays())
    planner = evaluate(env, lambda obs, info: int(plan.policy[info["state"]]), seeds)
    row("planner", planner, planner, "exact (shortest path on the table)")

    rng = np.random.default_rng(1)
    row("random", evaluate(env, lambda obs, info: int(rng.integers(6)), seeds), planner)

    t0 = time.perf_counter()
    Q = q_learning(env, args.q_episodes, gamma)
    dt = time.perf_counter() - t0
    row("q-learning", evaluate(env, lambda obs, info: int(np.argmax(Q[obs])), seeds), planner,
        f"{args.q_episodes} episodes, {dt:.1f} s")
    env.close()

    try:
        import stable_baselines3  # noqa: F401  # pyright: ignore[reportMissingImports]
        import torch  # pyright: ignore[reportMissingImports]
        from stable_baselines3.common.env_util import make_vec_env  # pyright: ignore[reportMissingImports]
    except ImportError:
        print("dqn, ppo       skipped: stable-baselines3 is not installed (pip install stable-baselines3)")
        return 0
    torch.set_num_threads(1)
    deep = {**kw, "observation": args.sb3_observation, "reward": args.sb3_reward}
    if args.sb3_reward == "dense":
        deep["distance"] = args.distance
        if args.shaping is not None:
            deep["shaping"] = args.shaping
    mode = f"{args.sb3_observation}/{args.sb3_reward}" + (f"/{args.distance}" if args.sb3_reward == "dense" else "")
    for name, algo, n_envs, deep_gamma, hp in _sb3_configs():
        env_kw = {**deep, "gamma": deep_gamma}
        for seed in range(args.sb3_seeds):
            train_env = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kw)
            model = algo("MlpPolicy", train_env, gamma=deep_gamma, seed=seed, verbose=0, device="cpu", **hp)
            t0 = time.perf_counter()
            model.learn(total_timesteps=args.sb3_steps)
            dt = time.perf_counter() - t0
            train_env.close()
            eval_env = gym.make(env_id, **env_kw)
            steps = evaluate(eval_env, lambda obs, info: int(model.predict(obs, deterministic=True)[0]), seeds)
            eval_env.close()
            row(f"{name} seed {seed}", steps, planner, f"{mode}, gamma {deep_gamma}, {args.sb3_steps} steps, {dt:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
