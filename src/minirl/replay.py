"""The replay buffer of the off-policy agents (DDPG, TD3, SAC).

All transitions live in one preallocated [capacity, width] float32 matrix, one row per
transition laid out as [obs | action | reward | next_obs | terminated]. Adding writes one row;
sampling gathers a whole batch with one indexing operation, no Python loop. On the CPU the matrix
is a NumPy array and torch reads it through a zero-copy view.

Only `terminated` is stored, not `truncated`: a time-limit cut is not a real end of the episode,
so its next state is bootstrapped like any other (Gymnasium 1.x separates the two flags).

With `keep_successes` below 1 the buffer holds an episode's transitions back until the episode
ends (`end_episode`), then keeps them all if the episode returned less than `success_return`, and
only with probability `keep_successes` otherwise: the buffer fills with the episodes that went
wrong, which is where there is most to learn on Hardcore (TD3-FORK's recipe, Wei and Ying 2021).
"""

import os
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch

from minirl.errors import UserError


def _physical_memory() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return 2**63


class Batch(NamedTuple):
    obs: torch.Tensor  # [B, obs_dim]
    actions: torch.Tensor  # [B, act_dim]
    rewards: torch.Tensor  # [B]
    next_obs: torch.Tensor  # [B, obs_dim]
    terminated: torch.Tensor  # [B], 1.0 where the episode really ended (no bootstrap)


class ReplayBuffer:
    """A ring buffer of `capacity` transitions; the oldest is overwritten when it is full."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device: str = "cpu",
                 keep_successes: float = 1.0, success_return: float = 250.0):
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.keep_successes, self.success_return = keep_successes, success_return
        self._episode: list[np.ndarray] | None = [] if keep_successes < 1 else None  # held back
        self.width = 2 * obs_dim + act_dim + 2
        self.device = torch.device(device)
        needed = capacity * self.width * 4
        if needed > _physical_memory():
            raise UserError(f"a replay buffer of {capacity:,} transitions needs "
                            f"{needed / 2**30:.1f} GiB, more than this machine's memory")
        self._rows = np.zeros((capacity, self.width), dtype=np.float32)
        self._storage = torch.from_numpy(self._rows)  # shares memory with _rows
        if self.device.type != "cpu":
            self._storage = self._storage.to(self.device)
        self.size = 0
        self._next = 0  # row the next transition is written to
        self._frozen_size = 0  # rows [0, _frozen_size) belong to the last frozen_state() ...
        self._overwritten: dict = {}  # ... which keeps the rows overwritten since, as they were

    def __len__(self) -> int:
        return self.size

    # ANCHOR: held_back_episodes
    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        row = np.concatenate([obs, action, [reward], next_obs, [float(terminated)]], dtype=np.float32)
        if self._episode is not None:
            self._episode.append(row)
        else:
            self._write(row)

    def end_episode(self, episode_return: float) -> None:
        """Store the held-back episode, or drop it (a success, with probability
        1 - keep_successes, drawn from torch's seeded generator); a no-op when nothing is held."""
        if self._episode is None:
            return
        if episode_return < self.success_return or float(torch.rand(())) < self.keep_successes:
            for row in self._episode:
                self._write(row)
        self._episode.clear()
    # ANCHOR_END: held_back_episodes

    def _write(self, row: np.ndarray) -> None:
        if self._next < self._frozen_size and self._next not in self._overwritten:
            self._overwritten[self._next] = (self._rows[self._next].copy() if self.device.type == "cpu"
                                             else self._storage[self._next].clone())
        if self.device.type == "cpu":
            self._rows[self._next] = row
        else:
            self._storage[self._next] = torch.from_numpy(row).to(self.device)
        self._next = (self._next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """A uniform random batch (with replacement), drawn from torch's seeded generator."""
        index = torch.randint(0, self.size, (batch_size,), device=self.device)
        rows = torch.index_select(self._storage, 0, index)  # one gather of whole rows
        o, a = self.obs_dim, self.act_dim
        return Batch(rows[:, :o], rows[:, o:o + a], rows[:, o + a], rows[:, o + a + 1:2 * o + a + 1],
                     rows[:, -1])

    def state_dict(self) -> dict:
        """The filled rows (a view on the CPU, as a module's state_dict holds its own tensors:
        whoever keeps it past the next `add` copies it, as TrainingRun's snapshots do)."""
        return {"rows": self._storage[:self.size].cpu(), "size": self.size, "next": self._next}

    def frozen_state(self) -> Callable[[], dict]:
        """This moment's state_dict, to be read later, after more adds: what TrainingRun keeps
        at every consistent point. Copying the rows at each episode's end would cost most of a
        second once they are a million; instead the buffer keeps the old contents of each row it
        overwrites from now on (only a full ring overwrites any), and the function returned puts
        them back in a copy. Each call replaces the previous one's function."""
        size, next_row = self.size, self._next
        overwritten: dict = {}
        self._frozen_size, self._overwritten = size, overwritten

        def state() -> dict:
            if self._overwritten is not overwritten:
                raise RuntimeError("a later frozen_state() has replaced this one")
            rows = self._storage[:size]
            if overwritten:
                rows = rows.clone()
                for index, old_row in overwritten.items():
                    rows[index] = torch.as_tensor(old_row, device=rows.device)
            return {"rows": rows.cpu(), "size": size, "next": next_row}
        return state

    def load_state_dict(self, state: dict) -> None:
        rows, size, next_row = state["rows"], int(state["size"]), int(state["next"])
        if rows.dim() != 2 or rows.shape[1] != self.width or rows.shape[0] > self.capacity:
            raise ValueError(f"replay rows of shape {tuple(rows.shape)} do not fit this buffer")
        if size != rows.shape[0] or not 0 <= next_row < self.capacity or rows.dtype != torch.float32:
            raise ValueError(f"replay state (size {size}, next {next_row}) does not fit its rows")
        self._storage[: rows.shape[0]] = rows.to(self.device)
        self.size, self._next = size, next_row
