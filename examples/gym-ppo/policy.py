"""A small hybrid searcher for ``avskit/AVS-v0``: hand-made features, a learned PPO policy.

The env's raw observations (pose, detections, field of view, visited poses, action mask)
become 18 numbers that do not depend on the scene, so that a policy trained on some
scenes runs on another:

* the detector now (1) and ever (1); the last detection's map point relative to the agent
  (distance / 5 m, cos and sin of the bearing from the heading: 3);
* per move action (forward, backward, rotate_cw, rotate_ccw): possible (4), leads to a
  visited pose (4), share of the candidate locations in view there not seen yet (4);
* moves left / 200 (1).

``train.py`` trains the policy; ``make_policy`` is the factory that
``avskit eval --policy examples/gym-ppo/policy.py:make_policy`` calls (the model file is
``$AVSKIT_PPO_MODEL``, default ``ppo_avs.zip`` next to this file).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import gymnasium
import numpy as np

#: the env observations the features are made from (env_kwargs of the factory below)
OBSERVATIONS = ["pose", "pose_index", "detections", "fov", "visited", "action_mask", "moves_left"]
N_FEATURES = 18
DEFAULT_MODEL = Path(__file__).resolve().parent / "ppo_avs.zip"


class SearchFeatures:
    """Turns one episode's observations into feature vectors (keeps what was seen)."""

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self.scene = self.env.scene
        self.n_moves = len(self.scene.actions)
        self.view_size = max(1, int(self.scene.L.sum(axis=1).max()))

    def reset(self) -> None:
        self.seen = False
        self.point = np.zeros(2)
        self.observed = np.zeros(self.scene.k, dtype=bool)

    def __call__(self, obs: dict) -> np.ndarray:
        sc = self.scene
        det = obs["detections"][0]
        detected = det[0] > 0
        if detected:
            self.seen, self.point = True, det[5:7].astype(float)
        else:
            self.observed |= obs["fov"].astype(bool)
        x, y, th = (float(v) for v in obs["pose"])
        rel = [0.0, 0.0, 0.0]
        if self.seen:
            dx, dy = self.point[0] - x, self.point[1] - y
            b = math.atan2(dy, dx) - th
            rel = [min(math.hypot(dx, dy), 5.0) / 5.0, math.cos(b), math.sin(b)]
        pose = int(obs["pose_index"])
        legal, visited, new = [], [], []
        for a in range(self.n_moves):
            nxt = int(sc.next_pose[pose, a])
            legal.append(float(nxt >= 0))
            visited.append(float(nxt >= 0 and obs["visited"][nxt]))
            new.append(float((sc.L[nxt] & ~self.observed).sum()) / self.view_size if nxt >= 0 else 0.0)
        moves_left = float(obs["moves_left"][0]) / self.env.max_moves
        return np.array([float(detected), float(self.seen), *rel, *legal, *visited, *new, moves_left],
                        dtype=np.float32)


class FeatureWrapper(gymnasium.ObservationWrapper):
    """The env with :class:`SearchFeatures` as its observation (for training)."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.features = SearchFeatures(env)
        self.observation_space = gymnasium.spaces.Box(-1.0, 1.0, (N_FEATURES,), np.float32)

    def reset(self, **kwargs):
        self.features.reset()
        return super().reset(**kwargs)

    def observation(self, obs):
        return self.features(obs)


def make_policy(env):
    """``avskit eval --policy`` factory: the trained PPO model, acting greedily."""
    try:
        from stable_baselines3 import PPO
    except ImportError:
        raise RuntimeError('the PPO example needs stable-baselines3: pip install -e ".[gym-train]"') from None
    path = Path(os.environ.get("AVSKIT_PPO_MODEL", str(DEFAULT_MODEL)))
    if not path.is_file():
        raise RuntimeError(f"no trained model {path}: train one with python examples/gym-ppo/train.py "
                           "(about 3 minutes on 2 cores)")
    model = PPO.load(str(path), device="cpu")
    features = SearchFeatures(env)

    def act(obs, info):
        action, _ = model.predict(features(obs), deterministic=True)
        return int(action)

    act.reset = features.reset
    return act


make_policy.env_kwargs = {"observations": OBSERVATIONS}
make_policy.label = "ppo"
