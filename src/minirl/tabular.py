"""Tabular Q-learning on a grid: the method the report rules out for BipedalWalker (its Section 1.4).

Watkins' Q-learning (Watkins and Dayan, 1992; Sutton and Barto, 2018, Section 6.5) keeps one number
Q(s, a) per state and action and moves it towards r + gamma max_a' Q(s', a'). A continuous problem
becomes a table by cutting every observation variable into `state_bins` equal bins and every action
variable into `action_bins` values, so that a state is the tuple of its bin indices and an action is
one point of a grid. With 10 bins for each of BipedalWalker's 24 variables that is 10^24 states.

The table is sparse: a dict from a state's bin indices to a row of its Q-values, with a row created
the first time the state is visited. Memory then grows with the states actually seen (at most one
per environment step), never with the size of the grid; a dense array would need 10^24 rows before
the first step. An unvisited state answers `q_init` for every action without being stored. The
table also counts its visits, so a run can measure how often a state is seen again.

Read top to bottom: Config -> discretisation -> the sparse table -> update -> acting -> train().
"""

import itertools
import math
import random
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from minirl.config import RunConfig
from minirl.errors import require
from minirl.training import TrainingRun

MAX_ACTIONS = 100_000  # a row per visited state holds one float per action: keep rows small


# ANCHOR: config
@dataclass
class Config(RunConfig):
    """Tabular Q-learning on a uniform grid of states and actions, with epsilon-greedy exploration."""

    state_bins: int = 10
    """Equal-width bins for each observation variable (the report's example uses 10)."""
    action_bins: int = 3
    """Evenly spaced values for each action variable, ends included; the actions are their grid."""
    obs_clip: float = 10.0
    """Observation bounds beyond +-obs_clip (infinite or huge) are cut to it before binning."""
    learning_rate: float = 0.1
    """Step size alpha of the Q-learning update."""
    gamma: float = 0.99
    """Discount factor."""
    epsilon_start: float = 1.0
    """Probability of a uniformly random action in the first episode."""
    epsilon_end: float = 0.05
    """Epsilon never decays below this."""
    epsilon_decay: float = 0.99
    """Epsilon is multiplied by this after every episode."""
    q_init: float = 0.0
    """Initial value of every Q(s, a), and the value of states never visited."""

    def __post_init__(self):
        super().__post_init__()
        require(self.state_bins >= 1, f"state_bins must be at least 1, got {self.state_bins}")
        require(self.action_bins >= 1, f"action_bins must be at least 1, got {self.action_bins}")
        require(self.obs_clip > 0, f"obs_clip must be positive, got {self.obs_clip}")
        require(0 < self.learning_rate <= 1,
                f"learning_rate must be in (0, 1], got {self.learning_rate}")
        require(0 < self.gamma <= 1, f"gamma must be in (0, 1], got {self.gamma}")
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            require(0 <= value <= 1, f"{name} must be in [0, 1], got {value}")
        require(self.epsilon_end <= self.epsilon_start, "epsilon_end must not exceed epsilon_start")
        require(0 < self.epsilon_decay <= 1,
                f"epsilon_decay must be in (0, 1], got {self.epsilon_decay}")
# ANCHOR_END: config


# ANCHOR: discretise
class UniformGrid:
    """Cuts each variable of a Box observation into `bins` equal bins between its bounds.

    Bounds are first clipped to [-clip, clip], so an infinite or huge bound still gives bins of
    finite width. A value below the lower bound falls in bin 0, one at or above the upper bound in
    bin `bins - 1`: every observation has a state, even one outside the declared box.
    """

    def __init__(self, low, high, bins: int, clip: float = 10.0):
        self.low = np.clip(np.asarray(low, dtype=np.float64), -clip, clip)
        self.high = np.clip(np.asarray(high, dtype=np.float64), -clip, clip)
        self.bins = int(bins)
        width = self.high - self.low
        # A variable with no width (low == high) always lands in bin 0.
        self.scale = np.divide(self.bins, width, out=np.zeros_like(width), where=width > 0)

    @property
    def n_states(self) -> int:
        """Cells of the grid: bins ** dims (a Python int, exact however large)."""
        return self.bins ** len(self.low)

    def index(self, obs) -> np.ndarray:
        """The bin index of each variable of `obs`: int32, each in [0, bins - 1]."""
        cell = np.floor((np.asarray(obs, dtype=np.float64) - self.low) * self.scale)
        return np.clip(cell, 0, self.bins - 1).astype(np.int32)

    def centre(self, index) -> np.ndarray:
        """The observation at the centre of the cell with bin indices `index` ([..., dims])."""
        return self.low + (np.asarray(index) + 0.5) / np.where(self.scale > 0, self.scale, np.inf)

    def key(self, obs) -> bytes:
        """The state of `obs` as a hashable key for the table (its bin indices' bytes)."""
        return self.index(obs).tobytes()


def action_grid(low, high, bins: int) -> np.ndarray:
    """Every combination of `bins` evenly spaced values per action variable: [bins ** dims, dims].

    With one value per variable it is the middle of the box; with two or more the ends are included.
    """
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    axes = [np.array([(lo + hi) / 2]) if bins == 1 else np.linspace(lo, hi, bins)
            for lo, hi in zip(low, high, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=np.float32).reshape(-1, len(low))
# ANCHOR_END: discretise


def table_entries(obs_dims: int, state_bins: int, act_dims: int = 0, action_bins: int = 1) -> int:
    """Q-values in a full table: state_bins ** obs_dims states times action_bins ** act_dims actions."""
    return state_bins ** obs_dims * action_bins ** act_dims


# ANCHOR: table
class SparseQTable:
    """Q(s, a) for the states seen so far: a dict from state key to a row of a growing array.

    `q[i]` holds the Q-values of the i-th state ever visited, `states[i]` its bin indices,
    `visits[i]` how many times an action was chosen there and `updates[i, a]` how many times
    Q(s, a) was updated. A state not in the dict has never been visited; its Q-values are all
    `q_init`, read without storing anything.
    """

    def __init__(self, obs_dims: int, n_actions: int, q_init: float = 0.0, capacity: int = 1024):
        self.obs_dims, self.n_actions, self.q_init = obs_dims, n_actions, float(q_init)
        self.rows: dict[bytes, int] = {}
        self.q = np.full((capacity, n_actions), self.q_init, dtype=np.float32)
        self.states = np.zeros((capacity, obs_dims), dtype=np.int32)
        self.visits = np.zeros(capacity, dtype=np.int64)
        self.updates = np.zeros((capacity, n_actions), dtype=np.int32)

    def __len__(self) -> int:
        return len(self.rows)

    def row(self, key: bytes) -> int:
        """The row of state `key`, created (all `q_init`) on first use."""
        i = self.rows.get(key)
        if i is None:
            i = len(self.rows)
            if i == len(self.q):  # full: double the arrays
                self.q = np.concatenate([self.q, np.full_like(self.q, self.q_init)])
                self.states = np.concatenate([self.states, np.zeros_like(self.states)])
                self.visits = np.concatenate([self.visits, np.zeros_like(self.visits)])
                self.updates = np.concatenate([self.updates, np.zeros_like(self.updates)])
            self.rows[key] = i
            self.states[i] = np.frombuffer(key, dtype=np.int32)
        return i

    def visit(self, key: bytes) -> tuple[int, bool]:
        """Count a visit to `key`; returns (its row, whether it had been visited before)."""
        i = self.row(key)
        seen = bool(self.visits[i] > 0)
        self.visits[i] += 1
        return i, seen

    def values(self, key: bytes) -> np.ndarray:
        """Q(key, .) for every action; `q_init` everywhere for a state never stored."""
        i = self.rows.get(key)
        return np.full(self.n_actions, self.q_init, dtype=np.float32) if i is None else self.q[i]

    def max_value(self, key: bytes) -> float:
        """max_a Q(key, a), without storing an unvisited state."""
        i = self.rows.get(key)
        return self.q_init if i is None else float(self.q[i].max())

    # --- checkpoints: flat tensors of the visited rows ------------------------------------------
    def state_dict(self) -> dict[str, torch.Tensor]:
        n = len(self.rows)
        return {"states": torch.from_numpy(self.states[:n].copy()),
                "q": torch.from_numpy(self.q[:n].copy()),
                "visits": torch.from_numpy(self.visits[:n].copy()),
                "updates": torch.from_numpy(self.updates[:n].copy())}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        states = state["states"].numpy().astype(np.int32).reshape(-1, self.obs_dims)
        q = state["q"].numpy().astype(np.float32).reshape(-1, self.n_actions)
        n, capacity = len(states), max(1024, 2 ** math.ceil(math.log2(max(len(states), 1))))
        self.q = np.full((capacity, self.n_actions), self.q_init, dtype=np.float32)
        self.states = np.zeros((capacity, self.obs_dims), dtype=np.int32)
        self.visits = np.zeros(capacity, dtype=np.int64)
        self.updates = np.zeros((capacity, self.n_actions), dtype=np.int32)
        self.q[:n], self.states[:n] = q, states
        self.visits[:n] = state["visits"].numpy()
        self.updates[:n] = state["updates"].numpy().reshape(-1, self.n_actions)
        self.rows = {states[i].tobytes(): i for i in range(n)}
# ANCHOR_END: table


# ANCHOR: update
def q_learning_update(table: SparseQTable, key: bytes, action: int, reward: float, next_key: bytes,
                      terminated: bool, learning_rate: float, gamma: float) -> float:
    """Q(s, a) <- Q(s, a) + alpha [r + gamma (1 - terminated) max_a' Q(s', a') - Q(s, a)].

    Only a real termination stops the bootstrap; a time-limit truncation (Pendulum's only ending)
    still bootstraps from s', as in the deep agents. Returns the TD error.
    """
    target = reward if terminated else reward + gamma * table.max_value(next_key)
    i = table.row(key)
    td_error = target - float(table.q[i, action])
    table.q[i, action] += learning_rate * td_error
    table.updates[i, action] += 1
    return td_error
# ANCHOR_END: update


# ANCHOR: act
def greedy(values: np.ndarray, rng) -> int:
    """argmax_a Q(s, a), ties broken uniformly at random (every action ties at a new state)."""
    best = np.flatnonzero(values == values.max())
    return int(best[0]) if len(best) == 1 else int(best[rng.randrange(len(best))])


def epsilon_greedy(values: np.ndarray, epsilon: float, rng) -> int:
    """A uniformly random action with probability epsilon, else the greedy one."""
    if rng.random() < epsilon:
        return rng.randrange(len(values))
    return greedy(values, rng)


def epsilon_at(config: Config, episode: int) -> float:
    """epsilon_start * epsilon_decay ** episode, floored at epsilon_end."""
    return max(config.epsilon_end, config.epsilon_start * config.epsilon_decay ** episode)
# ANCHOR_END: act


class TablePolicy(nn.Module):
    """The saved policy: the visited states' bin indices, their Q rows and visit counts, and the
    action grid, as buffers, so that its state_dict is a flat dict of tensors."""

    def __init__(self, table: SparseQTable, actions: np.ndarray):
        super().__init__()
        for name, tensor in table.state_dict().items():
            self.register_buffer(name, tensor)
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.float32))


def make_grids(config: Config, env) -> tuple[UniformGrid, np.ndarray]:
    """The state grid and the action grid of `config` for `env`."""
    grid = UniformGrid(env.observation_space.low, env.observation_space.high, config.state_bins,
                       config.obs_clip)
    actions = action_grid(env.action_space.low, env.action_space.high, config.action_bins)
    require(len(actions) <= MAX_ACTIONS,
            f"action_bins={config.action_bins} gives {len(actions)} actions; at most {MAX_ACTIONS}")
    return grid, actions


# ANCHOR: train
def train(config: Config, resume: bool = False):
    """Train tabular Q-learning on `config.env_id`; returns the run directory."""
    with TrainingRun("tabular", config, resume) as run:
        env = run.env
        grid, actions = make_grids(config, env)
        table = SparseQTable(len(grid.low), len(actions), config.q_init)
        run.start(extra_metrics=("epsilon", "states_visited", "revisit_fraction"), table=table)

        while run.budget_left():
            epsilon = epsilon_at(config, run.episode)
            obs, _ = env.reset(seed=run.episode_seed())
            key = grid.key(obs)
            episode_return, length, revisits, done = 0.0, 0, 0, False
            while not done:
                i, seen = table.visit(key)  # count the visit; was this state seen before?
                revisits += seen
                # Python's `random` is the generator TrainingRun checkpoints, so resuming is exact.
                action = epsilon_greedy(table.q[i], epsilon, random)
                obs, reward, terminated, truncated, _ = env.step(actions[action])
                next_key = grid.key(obs)
                q_learning_update(table, key, action, float(reward), next_key, terminated,
                                  config.learning_rate, config.gamma)
                key = next_key
                episode_return += float(reward)
                length += 1
                done = terminated or truncated
                run.count_step()
            run.end_episode(episode_return, length, epsilon=epsilon, states_visited=len(table),
                            revisit_fraction=revisits / length)
        return run.finish(TablePolicy(table, actions))
# ANCHOR_END: train


def table_from_weights(config: Config, weights: dict, env) -> tuple[UniformGrid, np.ndarray,
                                                                     SparseQTable]:
    """(state grid, action grid, Q-table) of a run's saved policy weights."""
    grid, actions = make_grids(config, env)
    table = SparseQTable(len(grid.low), len(actions), config.q_init)
    if weights:
        table.load_state_dict(weights)
    return grid, actions, table


def load_policy(config: Config, weights: dict, env):
    """The greedy policy of the table, for evaluation (no epsilon).

    A state the table never visited has no preference (every action ties at `q_init`), so the
    greedy action there is uniformly random, drawn from torch's generator, which `evaluate` seeds:
    evaluations reproduce, and in a state it has never seen the table acts like the random agent.
    """
    grid, actions, table = table_from_weights(config, weights, env)

    class TorchRandom:  # the two calls `greedy` makes, answered by torch's global generator
        @staticmethod
        def randrange(n: int) -> int:
            return int(torch.randint(n, ()).item())

    def policy(obs: np.ndarray) -> np.ndarray:
        return actions[greedy(table.values(grid.key(obs)), TorchRandom)]

    return policy
