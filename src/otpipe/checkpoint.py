"""Pytree checkpoints in safetensors: arrays only, no pickle, atomic writes.

A pytree is flattened to `{"path/to/leaf": array}`; reading needs a template of the
same structure (the freshly initialised state), so nothing in the file can decide
which Python objects get built.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np
from safetensors.numpy import load_file, save_file

from otpipe.io import atomic_path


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


def read_metadata(path: str | os.PathLike) -> dict:
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        return json.loads((f.metadata() or {}).get("otpipe", "{}"))


def load(path: str | os.PathLike, template: Any) -> Any:
    """Read the arrays of `path` into the structure (and dtypes) of `template`."""
    path = Path(path)
    try:
        arrays = load_file(str(path))
    except Exception as err:  # safetensors raises its own error types
        raise ValueError(f"{path}: not a readable safetensors checkpoint ({err})") from err
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    for p, like in leaves:
        key = _key(p)
        if key not in arrays:
            raise ValueError(f"{path}: checkpoint has no array {key!r}")
        value = arrays[key]
        if value.shape == (1,) and np.shape(like) == ():
            value = value.reshape(())  # scalars written as (1,) by otpipe 0.1.0 before a fix
        if value.shape != np.shape(like):
            raise ValueError(
                f"{path}: array {key!r} has shape {value.shape}, expected {np.shape(like)}"
            )
        restored.append(value.astype(np.asarray(like).dtype, copy=False))
    return jax.tree_util.tree_unflatten(treedef, restored)
