"""`TrainingRun`: the bookkeeping around every agent's training loop.

An agent's `train()` reads as the algorithm; this class does the rest, the same way for all:

    with TrainingRun("td3", config, resume) as run:   # run directory, seeding, Ctrl-C handling
        env = run.env
        ...networks, optimisers, buffer...
        run.start(actor=actor, critic=critic, ...)     # what a checkpoint holds; loads it on resume
        while run.budget_left():                       # False once the budget is spent
            obs, _ = env.reset(seed=run.episode_seed())
            ...
                run.count_step()                       # after each environment step
            run.end_episode(episode_return, length)    # metrics row, checkpoint, NaN check
        return run.finish(actor)                       # policy weights, final checkpoint

Resuming is exact: checkpoints are taken at episode boundaries and hold every module, optimiser,
buffer and random generator state, the training episodes are reset from seeds derived from the run
seed and the episode index, and metrics.csv is cut back to the checkpoint's episode, so a killed
and resumed run writes the same rows and ends with the same weights as one never interrupted.
"""

import dataclasses
import logging
import math
import os
import random
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from minirl import rundir
from minirl.checkpoint import load_state, save_state, save_weights
from minirl.config import RunConfig, config_differences
from minirl.envs import episode_seed, make_env, seed_everything
from minirl.errors import Diverged, Interrupted, UserError, first_line
from minirl.provenance import now_utc, provenance

# Progress lines go to the "minirl" logger: the CLI shows them on stderr, a notebook stays quiet.
log = logging.getLogger("minirl")


class TrainingRun:
    """Run directory, budget, checkpoints, metrics, progress bar and signals of one training run."""

    def __init__(self, algo: str, config: RunConfig, resume: bool = False):
        self.algo = algo
        self.config = config
        self.resume = resume
        path = config.run_dir or rundir.default_run_dir(config.env_id, algo, config.seed)
        self.dir = rundir.RunDir(path)
        self._check_run_dir()
        # Make the env before writing anything, so that a bad env id leaves no directory behind.
        self.env = make_env(config.env_id)
        torch.set_num_threads(config.torch_threads)
        # Subnormal numbers (Adam's squared-gradient averages of idle units decay into them)
        # take a slow path in the CPU's floating-point unit; flushing them to zero makes the
        # kernels that touch them many times faster (the appendix "Making it fast" measures it).
        torch.set_flush_denormal(config.flush_denormal)
        seed_everything(config.seed)
        self.env.action_space.seed(config.seed)
        self.episode = 0  # episodes finished
        self.env_steps = 0
        self._wall_before = 0.0  # training seconds spent before this process (resumed runs)
        self._components: dict = {}
        self._metrics = None
        self._progress = None
        self._interrupted = False
        self._checkpointed_episode = 0

    # --- setting up ----------------------------------------------------------------------
    def _check_run_dir(self) -> None:
        if not self.dir.exists():
            return
        if not self.resume:
            raise UserError(
                f"{self.dir.path} already holds a run; pass --resume to continue it "
                "or --run-dir to start another"
            )
        old = self.dir.read_config()
        if old["algo"] != self.algo:
            raise UserError(f"{self.dir.path} holds a {old['algo']} run, not {self.algo}")
        changed = config_differences(old["config"], dataclasses.asdict(self.config))
        if changed:
            details = ", ".join(f"{k}: {old['config'].get(k)!r} -> {getattr(self.config, k, None)!r}"
                                for k in changed)
            raise UserError(f"--resume with a different config than {self.dir.path} ({details})")

    def __enter__(self) -> "TrainingRun":
        self._previous_sigint = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def _on_sigint(self, signum, frame) -> None:
        self._interrupted = True  # acted on at the next count_step(), between two env steps

    def __exit__(self, exc_type, exc, tb) -> bool:
        signal.signal(signal.SIGINT, self._previous_sigint)
        if self._progress is not None:
            self._progress.close()
        if self._metrics is not None:
            self._metrics.close()
        self.env.close()
        if exc_type is Interrupted:
            self._save_checkpoint()
            print(f"\ninterrupted after {self.episode} episodes and {self.env_steps} steps; "
                  f"checkpoint saved. Resume with: minirl train {self.algo} --resume "
                  f"--run-dir {self.dir.path}", file=sys.stderr)  # always shown, even in Jupyter
            raise SystemExit(130)
        return False

    def start(self, extra_metrics: tuple[str, ...] = (), **components) -> None:
        """Register what a checkpoint holds (modules, optimisers, buffers); load it on resume."""
        self._components = components
        checkpoint = self.dir.file(rundir.CHECKPOINT)
        if self.resume and checkpoint.exists():
            try:
                state = load_state(checkpoint)
            except UserError as exc:
                previous = self.dir.file(rundir.PREVIOUS_CHECKPOINT)
                hint = (f"; the previous checkpoint is intact: `mv {previous} {checkpoint}` "
                        "and --resume again to continue from it") if previous.exists() else ""
                raise UserError(f"{exc}{hint}") from None
            self._load_checkpoint(state)
            log.info("resuming %s at episode %d, step %d", self.dir.path, self.episode,
                     self.env_steps)
            record = self.dir.read_config()
            record.setdefault("resumed", []).append(
                {"utc": now_utc(), "episode": self.episode, "provenance": provenance()})
        else:
            record = {"algo": self.algo, "config": dataclasses.asdict(self.config),
                      "provenance": provenance()}
        self.dir.write_config(record)
        columns = [*rundir.METRIC_COLUMNS, *extra_metrics]
        self._metrics = self.dir.open_metrics(columns, keep_episodes=self.episode)
        self._progress = tqdm(total=self.config.episodes, initial=self.episode, unit="ep",
                              desc=f"{self.algo} seed {self.config.seed}", disable=None,
                              dynamic_ncols=True)
        self._clock = time.perf_counter()

    # --- the loop ------------------------------------------------------------------------
    def budget_left(self, ignore_stop: bool = False) -> bool:
        """True while the budget (episodes, and total_steps if set) is not spent.

        A requested early stop (`stop_after_episodes`) also ends it, unless `ignore_stop`.
        """
        if not ignore_stop and self._stopped_early():
            return False
        if self.episode >= self.config.episodes:
            return False
        return self.config.total_steps is None or self.env_steps < self.config.total_steps

    def _stopped_early(self) -> bool:
        stop = self.config.stop_after_episodes
        return stop is not None and self.episode >= stop and self.budget_left(ignore_stop=True)

    def episode_seed(self) -> int:
        """The reset seed of the episode about to start."""
        return episode_seed(self.config.seed, self.episode)

    def count_step(self, n: int = 1) -> None:
        """Count `n` environment steps; a pending Ctrl-C is raised here, at a safe point."""
        self.env_steps += n
        if self._interrupted:
            raise Interrupted

    def wall_seconds(self) -> float:
        return self._wall_before + time.perf_counter() - self._clock

    def end_episode(self, episode_return: float, length: int, *, may_checkpoint: bool = True,
                    **extras: float) -> None:
        """Write the episode's metrics row; check for divergence; checkpoint when due.

        An agent whose state between episodes is not all in its components (PPO, mid-rollout)
        passes `may_checkpoint=False` and calls `checkpoint_if_due()` at its own safe points.
        """
        self._check_finite(extras)
        self.episode += 1
        wall = self.wall_seconds()
        self._metrics.append({"episode": self.episode, "env_steps": self.env_steps,
                              "return": float(episode_return), "length": int(length),
                              "wall_seconds": round(wall, 3), **extras})
        self._progress.update(1)
        self._progress.set_postfix(steps=self.env_steps, ret=f"{episode_return:.1f}",
                                   sps=f"{self.env_steps / max(wall, 1e-9):.0f}", refresh=False)
        if may_checkpoint:
            self.checkpoint_if_due()

    def checkpoint_if_due(self) -> None:
        """Checkpoint if `checkpoint_every` episodes have finished since the last checkpoint."""
        if self.episode - self._checkpointed_episode >= self.config.checkpoint_every:
            self._save_checkpoint()

    def finish(self, policy: torch.nn.Module | None) -> Path:
        """Save the policy weights and a final checkpoint; return the run directory.

        A run stopped early (`stop_after_episodes`) is not finished: it keeps only its checkpoint.
        """
        if self._stopped_early():
            self._save_checkpoint()
            log.info("stopped %s after %d episodes (resumable) -> %s", self.algo, self.episode,
                     self.dir.path)
            return self.dir.path
        if policy is not None:
            save_weights(self.dir.file(rundir.WEIGHTS), policy.state_dict(),
                         metadata={"algo": self.algo})
        self._save_checkpoint()
        log.info("trained %s: %d episodes, %d steps, %.0f s -> %s", self.algo, self.episode,
                 self.env_steps, self.wall_seconds(), self.dir.path)
        return self.dir.path

    # --- checkpoints ---------------------------------------------------------------------
    def _check_finite(self, extras: dict) -> None:
        bad = [k for k, v in extras.items() if isinstance(v, float) and not math.isfinite(v)]
        for name, obj in self._components.items():
            if isinstance(obj, torch.nn.Module):
                params = [p.detach().sum() for p in obj.parameters()]
                if params and not bool(torch.stack(params).isfinite().all()):
                    bad.append(name)
        if bad:
            raise Diverged(f"{', '.join(bad)} became NaN or infinite in episode {self.episode + 1}; "
                           f"the last good checkpoint in {self.dir.path} is kept")

    def _save_checkpoint(self) -> None:
        if not self._components:
            return
        state = {
            "counters": {"episode": self.episode, "env_steps": self.env_steps,
                         "wall_seconds": self.wall_seconds()},
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": _numpy_state_to_tree(np.random.get_state()),
                "python": _python_state_to_tree(random.getstate()),
                "action_space": self.env.action_space.np_random.bit_generator.state,
            },
            "components": {k: v.state_dict() for k, v in self._components.items()},
        }
        current = self.dir.file(rundir.CHECKPOINT)
        if current.exists():  # keep one older checkpoint, in case the newest is ever damaged
            os.replace(current, self.dir.file(rundir.PREVIOUS_CHECKPOINT))
        save_state(current, state)
        self._checkpointed_episode = self.episode

    def _load_checkpoint(self, state: dict) -> None:
        try:
            counters = state["counters"]
            for name, obj in self._components.items():
                obj.load_state_dict(state["components"][name])
            rng = state["rng"]
        except (KeyError, TypeError, RuntimeError, ValueError) as exc:
            raise UserError(f"checkpoint in {self.dir.path} does not match this agent: "
                            f"{first_line(exc)}") from None
        self.episode = self._checkpointed_episode = int(counters["episode"])
        self.env_steps = int(counters["env_steps"])
        self._wall_before = float(counters["wall_seconds"])
        torch.set_rng_state(rng["torch"])
        np.random.set_state(_numpy_state_from_tree(rng["numpy"]))
        random.setstate(_python_state_from_tree(rng["python"]))
        self.env.action_space.np_random.bit_generator.state = rng["action_space"]


def _numpy_state_to_tree(state) -> dict:
    name, keys, pos, has_gauss, cached = state
    return {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached": float(cached)}


def _numpy_state_from_tree(tree: dict):
    keys = tree["keys"].numpy().astype(np.uint32)
    return (tree["name"], keys, tree["pos"], tree["has_gauss"], tree["cached"])


def _python_state_to_tree(state) -> dict:
    version, internal, gauss = state
    return {"version": version, "internal": list(internal), "gauss": gauss}


def _python_state_from_tree(tree: dict):
    return (tree["version"], tuple(tree["internal"]), tree["gauss"])
