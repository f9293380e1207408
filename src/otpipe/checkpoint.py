"""Pytree checkpoints in safetensors: arrays only, no pickle, atomic writes.

A pytree is flattened to `{"path/to/leaf": array}`; reading needs a template of the
same structure (the freshly initialised state), so nothing in the file can decide
which Python objects get built.  Every way a file can be unusable (missing, empty,
truncated, not safetensors, sizes that do not match, NaN weights, a zero std) is a
`CheckpointError` (a `ValueError`) whose one-line message names the file.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path
from typing import Any

import jax
import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from otpipe.io import atomic_path

_KERNEL = re.compile(r"MLP_0/Dense_(\d+)/kernel")


def _key(path) -> str:
    parts = []
    for entry in path:
        for attr in ("key", "name", "idx"):
            if hasattr(entry, attr):
                parts.append(str(getattr(entry, attr)))
                break
        else:  # pragma: no cover - every jax key type has one of the above
            parts.append(str(entry))
    return "/".join(parts)


def flatten(tree: Any) -> dict[str, np.ndarray]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {_key(p): np.asarray(v) for p, v in leaves}


def save(path: str | os.PathLike, tree: Any, metadata: dict | None = None) -> Path:
    """Write `tree` to `path` atomically; `metadata` must be JSON-serialisable."""
    path = Path(path)
    # np.ascontiguousarray would turn 0-d arrays into shape (1,); asarray keeps scalars scalar.
    arrays = {k: np.asarray(v, order="C") for k, v in flatten(tree).items()}
    meta = {"otpipe": json.dumps(metadata or {}, sort_keys=True)}
    with atomic_path(path) as tmp:
        save_file(arrays, str(tmp), metadata=meta)
    return path


class CheckpointError(ValueError):
    """A checkpoint or policy file that cannot be used; the message names the file."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path, self.problem = Path(path), " ".join(problem.split())  # one line, whatever the reader said
        super().__init__(f"{path}: {self.problem}")


@contextlib.contextmanager
def _opened(path: Path):
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    if path.stat().st_size == 0:
        raise CheckpointError(path, "empty file (0 bytes), not a safetensors checkpoint")
    try:
        with safe_open(str(path), framework="numpy") as f:
            yield f
    except SafetensorError as err:
        raise CheckpointError(path, f"not a readable safetensors checkpoint, truncated or corrupt? ({err})") from err


def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata `save` stored, checked: a policy record (`kind` present) must
    declare sizes that the file's arrays have (see `check_policy_record`)."""
    path = Path(path)
    with _opened(path) as f:
        text = (f.metadata() or {}).get("otpipe", "{}")
        shapes = {key: tuple(f.get_slice(key).get_shape()) for key in f.keys()}
    try:
        meta = json.loads(text)
    except ValueError as err:
        raise CheckpointError(path, f"its metadata is not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise CheckpointError(path, "its metadata is not a JSON object")
    if "kind" in meta:
        check_policy_record(path, meta, shapes)
    return meta


def _positive_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def check_policy_record(path: str | os.PathLike, meta: dict, shapes: dict[str, tuple[int, ...]]) -> None:
    """The sizes a policy's metadata declares (`obs_dim`, `act_dim`, `hidden`) against
    its MLP's arrays, and its observation normalisation (`obs_mean`, `obs_std`).

    A loader builds the network from the metadata before it reads any array, so the
    metadata may not ask for more than the file holds; the normalisation must be
    finite with a positive std, or every action it computes would be NaN.
    """
    path = Path(path)
    for key in ("obs_dim", "act_dim"):
        if not _positive_int(meta.get(key)):
            raise CheckpointError(path, f"policy metadata {key!r} is {meta.get(key)!r}, expected a positive integer")
    hidden = meta.get("hidden")
    if not (isinstance(hidden, list) and all(_positive_int(h) for h in hidden)):
        raise CheckpointError(path, f"policy metadata 'hidden' is {hidden!r}, expected a list of positive integers")
    layers = sorted((int(m[1]), shape) for key, shape in shapes.items() if (m := _KERNEL.fullmatch(key)))
    kernels = [shape for _, shape in layers]
    widths = [meta["obs_dim"], *hidden]
    fits = (
        [index for index, _ in layers] == list(range(len(hidden) + 1))
        and all(len(shape) == 2 for shape in kernels)
        and [shape[0] for shape in kernels] == widths
        and [shape[1] for shape in kernels[:-1]] == hidden
        and kernels[-1][1] in (meta["act_dim"], 2 * meta["act_dim"])
    )
    if not fits:
        raise CheckpointError(
            path,
            f"policy metadata declares obs_dim {meta['obs_dim']}, hidden {hidden}, act_dim {meta['act_dim']}, "
            f"but the file's MLP kernels are {[list(s) for s in kernels]}",
        )
    mean, std = meta.get("obs_mean"), meta.get("obs_std")
    if (mean is None) != (std is None):
        raise CheckpointError(path, "policy metadata has one of obs_mean and obs_std without the other")
    for key, values in (("obs_mean", mean), ("obs_std", std)):
        if values is None:
            continue
        if not (isinstance(values, list) and len(values) == meta["obs_dim"]):
            raise CheckpointError(path, f"policy metadata {key!r} must be a list of obs_dim={meta['obs_dim']} numbers")
        numeric = [v if isinstance(v, (int, float)) and not isinstance(v, bool) else np.nan for v in values]
        array = np.asarray(numeric, np.float64)
        if not np.isfinite(array).all():
            at = int(np.flatnonzero(~np.isfinite(array))[0])
            raise CheckpointError(path, f"policy metadata {key!r} has a non-finite or non-numeric value at {at}")
        if key == "obs_std" and (array <= 0).any():
            at = int(np.flatnonzero(array <= 0)[0])
            raise CheckpointError(path, f"policy metadata 'obs_std' is {array[at]:g} at {at}; it must be positive")


def load(path: str | os.PathLike, template: Any) -> Any:
    """Read the arrays of `path` into the structure (and dtypes) of `template`.

    Each array's shape is checked before it is read, and one holding NaN or inf is
    refused: a checkpoint with non-finite weights can only produce non-finite scores.
    """
    path = Path(path)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    with _opened(path) as f:
        names = set(f.keys())
        for p, like in leaves:
            key = _key(p)
            if key not in names:
                raise CheckpointError(path, f"checkpoint has no array {key!r}")
            shape, (expected, dtype) = tuple(f.get_slice(key).get_shape()), _shape_and_dtype(like)
            scalar_as_1 = shape == (1,) and expected == ()  # scalars written as (1,) by otpipe 0.1.0
            if shape != expected and not scalar_as_1:
                raise CheckpointError(path, f"array {key!r} has shape {shape}, expected {expected}")
            value = f.get_tensor(key)
            if scalar_as_1:
                value = value.reshape(())
            if np.issubdtype(value.dtype, np.inexact) and not np.isfinite(value).all():
                bad = int((~np.isfinite(value)).sum())
                raise CheckpointError(path, f"array {key!r} has NaN or inf ({bad} of {value.size} values)")
            restored.append(value.astype(dtype, copy=False))
    return jax.tree_util.tree_unflatten(treedef, restored)


def _shape_and_dtype(like: Any) -> tuple[tuple[int, ...], np.dtype]:
    """A template leaf's shape and dtype: an array, a number, or a `jax.ShapeDtypeStruct`
    (what `jax.eval_shape` gives: a template without computing its values)."""
    if hasattr(like, "shape") and hasattr(like, "dtype"):
        return tuple(like.shape), np.dtype(like.dtype)
    return np.shape(like), np.asarray(like).dtype
