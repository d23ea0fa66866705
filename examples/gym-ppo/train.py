"""Train a small PPO policy on avskit/AVS-v0 and evaluate it beside the planners.

    pip install -e ".[gym-train]"
    python examples/gym-ppo/train.py                  # ~6 min on 2 CPU cores

Trains on the quick synthetic scenes easy-2 … easy-5 (gt detector, shaped reward), saves
``ppo_avs.zip``, then runs, on the held-out scene easy-1::

    avskit eval --scenes easy-1 --methods random,pomp-be-pd \
                --policy examples/gym-ppo/policy.py:make_policy --out results/gym-ppo
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

#: training reward: the paper's terms rescaled for PPO, plus distance-to-goal shaping
REWARD = {"found": 10.0, "move": -0.01, "revisit": -0.05, "failure": -1.0, "progress": 0.05}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train-scenes", default="easy-2,easy-3,easy-4,easy-5")
    ap.add_argument("--eval-scenes", default="easy-1")
    ap.add_argument("--timesteps", type=int, default=300_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=str(HERE / "ppo_avs.zip"))
    ap.add_argument("--out", default="results/gym-ppo", help="avskit eval output directory")
    ap.add_argument("--no-eval", action="store_true")
    args = ap.parse_args()

    try:
        import gymnasium
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
    except ImportError as exc:
        sys.exit(f'error: this example needs the gym-train extra ({exc.name} is missing): pip install -e ".[gym-train]"')

    import avskit.gym  # noqa: F401  (registers avskit/AVS-v0)
    from policy import OBSERVATIONS, FeatureWrapper

    torch.set_num_threads(1)
    scenes = [s for s in args.train_scenes.split(",") if s]

    def make(scene):
        return lambda: FeatureWrapper(gymnasium.make("avskit/AVS-v0", scene=scene, detector="gt",
                                                     observations=OBSERVATIONS, reward=REWARD))

    venv = VecMonitor(DummyVecEnv([make(s) for s in scenes]))
    venv.seed(args.seed)
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=256, n_epochs=4, learning_rate=3e-4, gamma=0.99,
                ent_coef=0.01, policy_kwargs={"net_arch": [64, 64]}, seed=args.seed, device="cpu", verbose=0)
    t0 = time.perf_counter()
    chunk = max(args.timesteps // 10, 2048)
    done = 0
    while done < args.timesteps:
        model.learn(min(chunk, args.timesteps - done), reset_num_timesteps=False)
        done = model.num_timesteps
        eps = list(model.ep_info_buffer)
        ret = sum(e["r"] for e in eps) / max(1, len(eps))
        length = sum(e["l"] for e in eps) / max(1, len(eps))
        print(f"{done:>8} steps  {time.perf_counter() - t0:6.0f} s  mean return {ret:6.2f}  "
              f"mean length {length:5.1f} (last {len(eps)} episodes)", flush=True)
    model.save(args.model)
    print(f"trained {done} steps in {time.perf_counter() - t0:.0f} s; saved {args.model}", flush=True)
    if args.no_eval:
        return
    cmd = ["avskit", "eval", "--scenes", args.eval_scenes, "--methods", "random,pomp-be-pd",
           "--policy", f"{HERE / 'policy.py'}:make_policy", "--seed", str(args.seed), "--out", args.out,
           "--overwrite", "--no-progress"]
    print("$ " + " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, env={**os.environ, "AVSKIT_PPO_MODEL": args.model})


if __name__ == "__main__":
    main()
