"""Making and seeding environments.

Every agent talks to Gymnasium through `make_env`, so an unknown id or an environment without a
continuous (Box) action space is refused in one place with one clear line.
"""

import random

import gymnasium as gym
import numpy as np
import torch

from minirl.errors import UserError, first_line

DEFAULT_ENV_ID = "BipedalWalker-v3"
SOLVED_RETURN = {"BipedalWalker-v3": 300.0, "BipedalWalkerHardcore-v3": 300.0}


def make_env(env_id: str = DEFAULT_ENV_ID, render_mode: str | None = None, **kwargs) -> gym.Env:
    """Create a Gymnasium environment, refusing ids that do not exist or lack a Box action space."""
    try:
        env = gym.make(env_id, render_mode=render_mode, **kwargs)
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, DependencyNotInstalled, ...
        raise UserError(f"cannot make environment {env_id!r}: {exc}") from None
    except (ImportError, AttributeError) as exc:  # "module:Env" naming a missing module or class
        raise UserError(f"cannot make environment {env_id!r}: {first_line(exc)}") from None
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise UserError(
            f"environment {env_id!r} has a {type(env.action_space).__name__} action space; "
            "minirl's agents need a continuous (Box) one"
        )
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise UserError(f"environment {env_id!r} needs a flat Box observation space")
    return env


FALL_REWARD = -100.0  # BipedalWalker's reward on the step its hull touches the ground (the episode ends)


# ANCHOR: training_reward
def training_reward(reward, terminated, config):
    """The reward an agent learns from: the environment's own, with a fall's -100 replaced by
    `config.fall_penalty` when that is set and every other reward multiplied by
    `config.reward_scale`.

    A training-only reshaping (`--fall-penalty`, `--reward-scale`): metrics.csv and every
    evaluation keep the environment's reward. Takes one step's reward and flag, or a vector
    environment's arrays.
    """
    fall_penalty, scale = config.fall_penalty, config.reward_scale
    if fall_penalty is None and scale == 1.0:
        return reward
    fell = np.logical_and(terminated, np.asarray(reward) == FALL_REWARD)
    shaped = np.where(fell, FALL_REWARD if fall_penalty is None else fall_penalty,
                      np.asarray(reward) * scale)
    return shaped.astype(np.asarray(reward).dtype) if np.ndim(reward) else float(shaped)
# ANCHOR_END: training_reward


def space_dims(env: gym.Env) -> tuple[int, int]:
    """(observation size, action size) of a flat Box environment."""
    return env.observation_space.shape[0], env.action_space.shape[0]


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators (the env is seeded at each reset)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def episode_seed(base_seed: int, episode: int) -> int:
    """The reset seed of training episode `episode` of a run with seed `base_seed`.

    Derived with NumPy's SeedSequence so that runs with neighbouring seeds do not share episodes,
    and so that a resumed run replays exactly the episodes the uninterrupted one would have.
    """
    return int(np.random.SeedSequence([base_seed, episode]).generate_state(1)[0])
