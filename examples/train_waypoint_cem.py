"""Learn to fly a quadrotor to a waypoint with the cross-entropy method (CEM) on :class:`imflysim.envs.NodeEnv`.

A linear policy (action = clip(W · obs/scale + b), velocity setpoints) is searched by CEM: each generation
draws ``--population`` parameter vectors from a Gaussian, flies each on the same ``--episodes`` seeds (one
episode is ``--episode-s`` of real simulation: JSBSim, our autopilot in Offboard, the EKF unless
``--estimator truth``), keeps the best ``--elite`` and refits the Gaussian to them. The candidates of a
generation fly side by side in a Gymnasium vector environment (``--envs`` copies; ``--async`` puts each in a
process of its own). After every generation the mean policy is flown on held-out seeds; the learning curve
(mean return and final distance, against hovering in place) is printed and, with ``--json``, written.
Plain numpy: no deep-learning stack needed. docs/learning.md shows a measured curve.

Usage: .venv/bin/python examples/train_waypoint_cem.py [--generations 8] [--population 12] [--envs 4] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np

from imflysim.envs import EnvConfig, NodeEnv
from imflysim.envs.observations import BASE_FIELDS

SCALE = np.array([5, 5, 2, 0.5, 0.5, 1, 1, 20, 10, 10, 5, 5, 5, 2], np.float64)
"""Observation scaling, one per field of BASE_FIELDS (velocities in 5 m/s, positions in 10 m, …)."""
assert len(SCALE) == len(BASE_FIELDS)
N_OBS, N_ACT = len(BASE_FIELDS), 3
N_PARAMS = N_ACT * N_OBS + N_ACT


def act(params: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The linear policy: params (..., N_PARAMS), obs (..., N_OBS) → actions (..., 3) in −1..1."""
    w = params[..., : N_ACT * N_OBS].reshape(*params.shape[:-1], N_ACT, N_OBS)
    b = params[..., N_ACT * N_OBS :]
    return np.clip(np.einsum("...ij,...j->...i", w, obs / SCALE) + b, -1.0, 1.0).astype(np.float32)


def fly(envs: gymnasium.vector.VectorEnv, params: np.ndarray, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``params[k]`` on ``seeds[k]`` in sub-environment k (one episode each): returns and final distances."""
    obs, _ = envs.reset(seed=seeds)
    n = envs.num_envs
    returns, final_distance = np.zeros(n), np.zeros(n)
    alive = np.ones(n, bool)
    while alive.any():
        obs, reward, terminated, truncated, info = envs.step(act(params, obs))
        returns += np.where(alive, reward, 0.0)
        ended = alive & (terminated | truncated)
        final_distance[ended] = info["distance_m"][ended]
        alive &= ~ended
    return returns, final_distance


def evaluate(envs, params_list: np.ndarray, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Every candidate on every seed, in batches of ``envs.num_envs``: (candidates,) mean return and distance."""
    jobs = [(c, s) for c in range(len(params_list)) for s in seeds]
    returns = np.zeros((len(params_list), len(seeds)))
    distance = np.zeros_like(returns)
    n = envs.num_envs
    for start in range(0, len(jobs), n):
        batch = jobs[start : start + n]
        batch += [batch[-1]] * (n - len(batch))  # pad the last batch (its repeats are discarded)
        r, d = fly(envs, np.stack([params_list[c] for c, _ in batch]), [s for _, s in batch])
        for k, (c, s) in enumerate(batch[: len(jobs) - start]):
            returns[c, seeds.index(s)] = r[k]
            distance[c, seeds.index(s)] = d[k]
    return returns.mean(axis=1), distance.mean(axis=1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--generations", type=int, default=8)
    p.add_argument("--population", type=int, default=12)
    p.add_argument("--elite", type=int, default=3)
    p.add_argument("--episodes", type=int, default=2, help="seeds each candidate flies per generation")
    p.add_argument("--test-seeds", type=int, default=4, help="held-out seeds the mean policy flies")
    p.add_argument("--episode-s", type=float, default=4.0)
    p.add_argument("--target-radius-m", type=float, default=10.0)
    p.add_argument("--estimator", choices=["ekf", "truth"], default="ekf")
    p.add_argument("--envs", type=int, default=4, help="sub-environments of the vector env")
    p.add_argument("--async", dest="use_async", action="store_true", help="AsyncVectorEnv: a process per env")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json")
    args = p.parse_args()
    config = EnvConfig(episode_s=args.episode_s, target_radius_m=args.target_radius_m, estimator=args.estimator)
    vector = gymnasium.vector.AsyncVectorEnv if args.use_async else gymnasium.vector.SyncVectorEnv
    envs = vector([lambda: NodeEnv(config)] * args.envs)
    rng = np.random.default_rng(args.seed)
    mean, std = np.zeros(N_PARAMS), np.full(N_PARAMS, 0.5)
    test_seeds = [10_000 + k for k in range(args.test_seeds)]
    hover_return, hover_distance = evaluate(envs, np.zeros((1, N_PARAMS)), test_seeds)
    curve = []
    t0 = time.perf_counter()
    steps_per_episode = config.episode_steps
    print(f"hover in place (zero policy): return {hover_return[0]:.2f}, final distance {hover_distance[0]:.2f} m")
    print(
        "| generation | population mean return | elite mean return | mean policy: return | final distance m | wall s |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for g in range(args.generations):
        candidates = mean + std * rng.standard_normal((args.population, N_PARAMS))
        seeds = [int(s) for s in rng.integers(0, 1_000_000, args.episodes)]
        returns, _ = evaluate(envs, candidates, seeds)
        elite = candidates[np.argsort(returns)[-args.elite :]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.02
        test_return, test_distance = evaluate(envs, mean[None, :], test_seeds)
        row = {
            "generation": g + 1,
            "population_mean_return": float(returns.mean()),
            "elite_mean_return": float(np.sort(returns)[-args.elite :].mean()),
            "test_return": float(test_return[0]),
            "test_final_distance_m": float(test_distance[0]),
            "wall_s": time.perf_counter() - t0,
            "env_steps": (g + 1) * (args.population * args.episodes + args.test_seeds) * steps_per_episode,
        }
        curve.append(row)
        print(
            f"| {g + 1} | {row['population_mean_return']:.2f} | {row['elite_mean_return']:.2f} | "
            f"{row['test_return']:.2f} | {row['test_final_distance_m']:.2f} | {row['wall_s']:.0f} |"
        )
    envs.close()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "args": vars(args),
                    "hover": {"return": float(hover_return[0]), "final_distance_m": float(hover_distance[0])},
                    "curve": curve,
                    "policy": mean.tolist(),
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
