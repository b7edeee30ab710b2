"""Pickle-free, atomic save and load of nested training state.

A checkpoint is a nested structure of dicts, lists, tensors and plain JSON values: module and
optimiser `state_dict()`s, the replay buffer, RNG states, counters. `save_state` stores every
tensor in a safetensors file and the rest of the structure, as JSON, in that file's metadata.
Loading never unpickles anything, so a checkpoint from a stranger cannot run code.

Writes are atomic: the file is written beside its destination, flushed to disk, then renamed over
it, so a run killed mid-write leaves the previous checkpoint intact.

Every file also carries a SHA-256 of its tensors (and, for checkpoints, the algorithm, seed and
config digest of the run it belongs to) in its metadata. safetensors itself has no checksum, so a
flipped bit would otherwise load silently; here it is refused.
"""

import hashlib
import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from minirl.errors import UserError, first_line

_TREE_KEY = "minirl.tree"
_SHA_KEY = "minirl.sha256"


def tensors_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over every tensor's name, dtype, shape and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().to("cpu").contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        if tensor.numel():
            digest.update(tensor.reshape(-1).view(torch.uint8).numpy())
    return digest.hexdigest()


def _verify(path: Path, tensors: dict, metadata: dict, required: bool) -> None:
    expected = metadata.get(_SHA_KEY)
    if expected is None:
        if required:
            raise UserError(f"{path} carries no checksum; minirl refuses to load it")
        return
    if tensors_digest(tensors) != expected:
        raise UserError(f"{path} is damaged: its tensors do not match their checksum")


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


def fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (a rename is durable only once its folder is synced)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write, previous: Path | None = None) -> None:
    """Call `write(tmp_path)`, fsync the result, then rename it over `path`.

    With `previous`, the file being replaced is kept there, and `path` is present at every
    instant: the old file is hard-linked to `previous` (it never leaves `path`) before the new
    one is renamed over it. If writing fails (a full or read-only disk), the half-written file
    is removed and `path` is left as it was; the OSError goes to the caller.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        if previous is not None and path.exists():
            link = Path(previous).with_name(f".{Path(previous).name}.tmp")
            link.unlink(missing_ok=True)
            os.link(path, link)
            os.replace(link, previous)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def save_state(path: Path, tree, identity: dict[str, str] | None = None,
               previous: Path | None = None) -> None:
    """Save a nested structure of tensors and JSON values to `path` (safetensors, atomic).

    `identity` (algorithm, seed, config digest) is stored beside the checksum and checked on load;
    with `previous`, the file being replaced is kept there (see `atomic_write`).
    """
    tensors: dict[str, torch.Tensor] = {}
    skeleton = _flatten(tree, tensors)
    metadata = {_TREE_KEY: json.dumps(skeleton), _SHA_KEY: tensors_digest(tensors),
                **{f"minirl.{k}": str(v) for k, v in (identity or {}).items()}}

    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata), previous)


def load_state(path: Path, identity: dict[str, str] | None = None):
    """Load what `save_state` wrote; a missing, damaged, foreign or crafted file raises UserError.

    With `identity`, the file must have been written for that algorithm, seed and config; a
    value of `identity` may be a tuple of the values accepted.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no checkpoint at {path}")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
            tensors = {name: handle.get_tensor(name) for name in handle.keys()}  # noqa: SIM118
        skeleton = json.loads(metadata[_TREE_KEY])
    except (SafetensorError, OSError, ValueError, KeyError, RecursionError) as exc:
        raise UserError(f"{path} is not a readable minirl checkpoint: {first_line(exc)}") from None
    _verify(path, tensors, metadata, required=True)
    for key, value in (identity or {}).items():
        accepted = value if isinstance(value, tuple) else (value,)
        found = metadata.get(f"minirl.{key}")
        if found not in {str(v) for v in accepted}:
            raise UserError(f"{path} belongs to another run ({key} {found!r}, this run "
                            f"{accepted[0]!r})")
    try:
        return _unflatten(skeleton, tensors)
    except (KeyError, TypeError, ValueError, RecursionError) as exc:
        raise UserError(f"{path} is not a readable minirl checkpoint: {first_line(exc)}") from None


def save_weights(path: Path, state_dict: dict[str, torch.Tensor], metadata: dict[str, str] | None = None) -> None:
    """Save a flat `state_dict` (a policy's weights) as a plain safetensors file, atomically."""
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state_dict.items()}
    metadata = {**(metadata or {}), _SHA_KEY: tensors_digest(tensors)}
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))


def read_metadata(path: Path) -> dict[str, str]:
    """The metadata of a safetensors file ({} if it has none); a broken file raises UserError."""
    try:
        with safe_open(str(path), framework="pt") as handle:
            return handle.metadata() or {}
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserError(f"{path} is not a readable safetensors file: {first_line(exc)}") from None


def load_weights(path: Path) -> dict[str, torch.Tensor]:
    """Load a flat safetensors state dict; anything else (a pickle, a truncated file) is refused.

    A file with a checksum must match it; files written before checksums existed (the earliest
    committed policies) have none and are read as they are.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no weights at {path}")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserError(f"{path} is not a readable safetensors file: {first_line(exc)}") from None
    _verify(path, tensors, read_metadata(path), required=False)
    return tensors
