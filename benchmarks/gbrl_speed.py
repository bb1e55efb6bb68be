"""GBRL speed on this machine: the agent's update rate against Stable-Baselines3's TD3, and the
steps per second of stage 2 (reward-free, labelled by the balls) against plain training.

    python benchmarks/gbrl_speed.py            # full sizes, a few minutes
    python benchmarks/gbrl_speed.py --quick    # small sizes, under a minute

Both comparisons run in one process, one torch thread each, same network sizes (256, 128) and
batch 128; medians over repeats. Stable-Baselines3 is optional (pip install stable-baselines3).
"""

import argparse
import statistics
import time

import numpy as np
import torch

from gbrl_adapter import Config, Trainer
from gbrl_adapter.agents import TD3
from gbrl_adapter.buffers import ReplayBuffer
from gbrl_adapter.scenarios import make_env


def median_rate(fn, count, repeats):
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        rates.append(count / (time.perf_counter() - start))
    return statistics.median(rates)


def our_td3_updates(n_updates, repeats):
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(7, 2, 10_000)
    for _ in range(10_000):
        buffer.add(rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 2), rng.normal(), rng.uniform(-1, 1, 7), 0.0)
    agent = TD3(7, 2, hidden=(256, 128), seed=0)

    def run():
        for _ in range(n_updates):
            agent.update(buffer.sample(128, rng))

    return median_rate(run, n_updates, repeats)


def sb3_td3_updates(n_updates, repeats):
    try:
        from stable_baselines3 import TD3 as SB3TD3
    except ImportError:
        return None
    env = make_env("GridMaze-Large-v0")
    model = SB3TD3("MlpPolicy", env, batch_size=128, learning_starts=10_000, seed=0, device="cpu",
                   policy_kwargs={"net_arch": {"pi": [256, 128], "qf": [256, 128]}}, verbose=0)
    model.learn(total_timesteps=10_000)          # fills the buffer with random steps, no updates
    return median_rate(lambda: model.train(gradient_steps=n_updates, batch_size=128), n_updates, repeats)


def stage_rates(pretrain_steps, finetune_steps, repeats):
    """Stage 2 steps/s, with and without the balls, on the large maze after the same stage 1."""
    base = {"pretrain_steps": pretrain_steps, "finetune_steps": finetune_steps, "eval_every": 10**9,
            "checkpoint_every": 10**9, "rebuild_every": min(Config().rebuild_every, finetune_steps // 2)}
    trainer = Trainer(Config(**base))
    trainer.pretrain()
    state = trainer.state()
    rates = {}
    variants = {"plain TD3, with reward": {"finetune_reward": True},
                "GBRL stage 2, value_timing=update": {"value_timing": "update"},
                "GBRL stage 2, value_timing=collect": {"value_timing": "collect"}}
    for name, extra in variants.items():
        def run(extra=extra):
            t = Trainer(Config(**base, **extra))
            t.agent.load_state_dict(state["agent"])
            t.encoder.load_state_dict(state["encoder"])
            t.dstar.load_state_dict(state["dstar"])
            t.approximator.regressor = state["approximator"]
            t._values, t.stage, t.stage1_size = state["values"], "finetune", state["stage1_size"]
            t.labelled = state["labelled"]
            t.finetune()
        rates[name] = median_rate(run, finetune_steps, repeats)
    return rates


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    n_updates, repeats = (300, 3) if args.quick else (2000, 5)
    pre, fine = (2000, 1000) if args.quick else (10_000, 6000)
    ours, sb3 = our_td3_updates(n_updates, repeats), sb3_td3_updates(n_updates, repeats)
    print("| agent updates (TD3, batch 128, 256-128 nets) | updates/s | ratio |")
    print("|---|---:|---:|")
    if sb3 is not None:
        print(f"| Stable-Baselines3 TD3 | {sb3:.0f} | 1.00 |")
    print(f"| gbrl_adapter TD3 | {ours:.0f} | {ours / sb3:.2f} |" if sb3 else f"| gbrl_adapter TD3 | {ours:.0f} | |")
    rates = stage_rates(pre, fine, max(1, repeats // 2 + 1))
    plain = rates["plain TD3, with reward"]
    print(f"\n| GridMaze-Large-v0, {fine} steps after {pre} of stage 1, rebuild every "
          f"{min(Config().rebuild_every, fine // 2)} | steps/s | ratio |")
    print("|---|---:|---:|")
    for name, rate in rates.items():
        print(f"| {name} | {rate:.0f} | {rate / plain:.2f} |")


if __name__ == "__main__":
    main()
