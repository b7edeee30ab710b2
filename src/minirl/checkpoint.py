"""Pickle-free, atomic save and load of nested training state.

A checkpoint is a nested structure of dicts, lists, tensors and plain JSON values: module and
optimiser `state_dict()`s, the replay buffer, RNG states, counters. `save_state` stores every
tensor in a safetensors file and the rest of the structure, as JSON, in that file's metadata.
Loading never unpickles anything, so a checkpoint from a stranger cannot run code.

Writes are atomic: the file is written beside its destination, flushed to disk, then renamed over
it, so a run killed mid-write leaves the previous checkpoint intact.
"""

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from minirl.errors import UserError, first_line

_TREE_KEY = "minirl.tree"


def _flatten(value, tensors: dict[str, torch.Tensor]):
    """Replace every tensor in `value` by a reference, collecting the tensors in `tensors`."""
    if isinstance(value, torch.Tensor):
        name = f"t{len(tensors)}"
        tensors[name] = value.detach().to("cpu").contiguous()
        return {"__tensor__": name}
    if isinstance(value, dict):  # keys may be ints (optimiser state), so store them as pairs
        return {"__dict__": [[k, _flatten(v, tensors)] for k, v in value.items()]}
    if isinstance(value, (list, tuple)):
        return [_flatten(v, tensors) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot checkpoint a value of type {type(value).__name__}")


def _unflatten(value, tensors: dict[str, torch.Tensor]):
    if isinstance(value, dict) and "__tensor__" in value:
        return tensors[value["__tensor__"]]
    if isinstance(value, dict) and "__dict__" in value:
        return {k: _unflatten(v, tensors) for k, v in value["__dict__"]}
    if isinstance(value, list):
        return [_unflatten(v, tensors) for v in value]
    return value


def atomic_write(path: Path, write) -> None:
    """Call `write(tmp_path)`, fsync the result, then rename it over `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def save_state(path: Path, tree) -> None:
    """Save a nested structure of tensors and JSON values to `path` (safetensors, atomic)."""
    tensors: dict[str, torch.Tensor] = {}
    skeleton = _flatten(tree, tensors)
    metadata = {_TREE_KEY: json.dumps(skeleton)}
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))


def load_state(path: Path):
    """Load what `save_state` wrote; a missing, truncated or foreign file raises `UserError`."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no checkpoint at {path}")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
            tensors = {name: handle.get_tensor(name) for name in handle.keys()}  # noqa: SIM118
        skeleton = json.loads(metadata[_TREE_KEY])
    except (SafetensorError, OSError, ValueError, KeyError) as exc:
        raise UserError(f"{path} is not a readable minirl checkpoint: {first_line(exc)}") from None
    return _unflatten(skeleton, tensors)


def save_weights(path: Path, state_dict: dict[str, torch.Tensor], metadata: dict[str, str] | None = None) -> None:
    """Save a flat `state_dict` (a policy's weights) as a plain safetensors file, atomically."""
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state_dict.items()}
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))


def load_weights(path: Path) -> dict[str, torch.Tensor]:
    """Load a flat safetensors state dict; anything else (a pickle, a truncated file) is refused."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no weights at {path}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserError(f"{path} is not a readable safetensors file: {first_line(exc)}") from None
