"""Several environments stepped together, with seeded resets and checkpointable state.

`SeededVectorEnv` wraps `gymnasium.vector.SyncVectorEnv` with autoreset disabled, and resets each
finished sub-environment itself, from the next seed of the run's episode-seed sequence. That gives
two properties the on-policy agent needs:

- the final observation of a finished episode is returned beside the reset one, so a time-limit
  truncation can be bootstrapped from V(final observation);
- the state is resumable: an environment's state is fixed by its reset seed and the actions taken
  since (Box2D is deterministic), so a checkpoint stores those, and loading it replays the actions.
"""

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from minirl.envs import episode_seed, make_env


class SeededVectorEnv:
    """`num_envs` copies of `env_id`; episode k (counted over all copies) resets with seed(k)."""

    def __init__(self, env_id: str, num_envs: int, base_seed: int):
        self.env_id, self.num_envs, self.base_seed = env_id, num_envs, base_seed
        make_env(env_id).close()  # refuse a bad id or action space with minirl's clear message
        self.envs = SyncVectorEnv([lambda: gym.make(env_id) for _ in range(num_envs)],
                                  autoreset_mode=AutoresetMode.DISABLED)
        self.single_action_space = self.envs.single_action_space
        self.single_observation_space = self.envs.single_observation_space
        self.episodes_started = 0
        self._seeds = [0] * num_envs  # reset seed of each copy's current episode
        self._actions: list[list[np.ndarray]] = [[] for _ in range(num_envs)]
        self.obs = None

    def _next_seeds(self, mask: np.ndarray) -> list[int]:
        seeds = []
        for i in range(self.num_envs):
            if mask[i]:
                self._seeds[i] = episode_seed(self.base_seed, self.episodes_started)
                self._actions[i] = []
                self.episodes_started += 1
            seeds.append(self._seeds[i])
        return seeds

    def reset(self) -> np.ndarray:
        """Start a fresh episode in every copy; returns observations [num_envs, obs_dim]."""
        mask = np.ones(self.num_envs, dtype=bool)
        self.obs, _ = self.envs.reset(seed=self._next_seeds(mask))
        return self.obs

    def step(self, actions: np.ndarray):
        """Step every copy; finished copies are reset at once.

        Returns (obs, rewards, terminated, truncated, final_obs): `obs` is what the policy sees
        next (the reset observation where an episode ended), `final_obs` the observation each
        copy reached with this step (the last one of an episode where it ended).
        """
        for i in range(self.num_envs):
            self._actions[i].append(np.array(actions[i], dtype=np.float32))
        final_obs, rewards, terminated, truncated, _ = self.envs.step(actions)
        done = terminated | truncated
        obs = final_obs
        if done.any():
            obs, _ = self.envs.reset(seed=self._next_seeds(done), options={"reset_mask": done})
            obs = np.where(done[:, None], obs, final_obs)
        self.obs = obs
        return obs, rewards, terminated, truncated, final_obs

    def state_dict(self) -> dict:
        return {"episodes_started": self.episodes_started, "seeds": list(self._seeds),
                "actions": [torch.from_numpy(np.asarray(a, dtype=np.float32).reshape(
                    len(a), *self.single_action_space.shape)) for a in self._actions]}

    def load_state_dict(self, state: dict) -> None:
        """Recreate each copy's state: reset with its seed, then replay its actions."""
        self.episodes_started = int(state["episodes_started"])
        self._seeds = [int(s) for s in state["seeds"]]
        self._actions = [list(acts.numpy()) for acts in state["actions"]]
        if self.episodes_started == 0:  # saved before the first reset: nothing to recreate
            self.obs = None
            return
        self.envs.reset(seed=self._seeds)
        obs = []
        for env, seed, actions in zip(self.envs.envs, self._seeds, self._actions, strict=True):
            o, _ = env.reset(seed=seed)
            for a in actions:
                o, *_ = env.step(a)
            obs.append(o)
        self.obs = np.stack(obs).astype(np.float32)

    def close(self) -> None:
        self.envs.close()
