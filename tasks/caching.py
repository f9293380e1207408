"""Cache keys from file contents, configs and task source; content-addressed outputs.

Prefect's INPUTS policy would cloudpickle the arguments; our arguments are paths,
and a path says nothing about what is in it.  `input_digest` hashes what the path
arguments hold (every file below a folder), the JSON of the other arguments and the
task's source code.  A task writes its output to `artifact_dir(task, digest)`, and
the cache key is that digest, so:

- a rerun with unchanged inputs hits the cache and redoes nothing;
- any change to the data, the config or the task's code misses it;
- a cached result whose output folder was deleted is recomputed, not trusted
  (`submit_cached` refreshes the cache entry of such a call).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
from pathlib import Path
from typing import Any, Callable

from otpipe import workspace

_memo: dict[tuple, str] = {}


def file_digest(path: Path) -> str:
    stat = path.stat()
    memo_key = (str(path), stat.st_size, stat.st_mtime_ns)
    if memo_key not in _memo:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _memo[memo_key] = h.hexdigest()
    return _memo[memo_key]


def path_digest(path: str | os.PathLike) -> str:
    """Hash of a file, or of every file below a folder (names and contents)."""
    path = Path(path)
    if path.is_file():
        return file_digest(path)
    if not path.is_dir():
        return "missing"
    h = hashlib.sha256()
    for file in sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith(".")):
        h.update(str(file.relative_to(path)).encode())
        h.update(file_digest(file).encode())
    return h.hexdigest()


def _describe(value: Any) -> Any:
    if isinstance(value, os.PathLike):
        return {"path_digest": path_digest(value)}
    if isinstance(value, dict):
        return {str(k): _describe(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_describe(v) for v in value]
    return value


def source_digest(fn: Callable) -> str:
    """Digest of a function's source, remembered on the function: a task shipped to a Dask
    worker arrives as code without a source file, and takes its digest along."""
    if not hasattr(fn, "__otpipe_source_digest__"):
        fn.__otpipe_source_digest__ = hashlib.sha256(inspect.getsource(fn).encode()).hexdigest()
    return fn.__otpipe_source_digest__


def input_digest(fn: Callable, parameters: dict[str, Any]) -> str:
    """Digest of a task's code and arguments; `Path` arguments count by their contents."""
    fn = getattr(fn, "fn", fn)  # a Prefect Task wraps the function
    payload = json.dumps(
        {"task": fn.__qualname__, "source": source_digest(fn), "args": _describe(parameters)},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def artifact_dir(fn: Callable, parameters: dict[str, Any]) -> Path:
    """Where the task `fn` called with `parameters` keeps its output."""
    fn = getattr(fn, "fn", fn)
    return workspace.home() / "artifacts" / fn.__name__ / input_digest(fn, parameters)


def remember_sources(*tasks) -> None:
    """Take the tasks' source digests now, at import: a long run must not read a source
    file edited since it started (the line numbers no longer match, and the code that
    runs is the imported one).  Each tasks module calls it for its cached tasks."""
    for task in tasks:
        source_digest(getattr(task, "fn", task))


def content_cache_key(context, parameters: dict[str, Any]) -> str:
    """Prefect `cache_key_fn` for tasks whose output lives in `artifact_dir`."""
    fn = context.task.fn
    return f"{fn.__name__}-{input_digest(fn, parameters)}"


# The options of every task whose output lives in `artifact_dir`: `@task(name=..., **CACHED)`.
CACHED = dict(cache_key_fn=content_cache_key, persist_result=True, result_serializer="json")


def submit_cached(task, **parameters):
    """Submit `task`, refreshing its cache entry when its artifact is gone from disk."""
    if not artifact_dir(task, parameters).exists():
        task = task.with_options(refresh_cache=True)
    return task.submit(**parameters)


def run_cached(task, **parameters):
    return submit_cached(task, **parameters).result()
