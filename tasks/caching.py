"""Cached steps: a result is reused only if the current code, given the same inputs, would make it.

A step's cache key is the digest of

- its inputs: paths count by the contents of what they hold (every file below a
  folder), configs by their fields, everything else by its JSON;
- the code it runs: the task's own module and every module of `tasks` and `otpipe`
  in its import closure (found by reading their `import` statements, function-local
  ones included), the data files of the packages among them (the shipped behaviour
  policies), and the installed versions of the numerical libraries
  (`NUMERIC_LIBRARIES`).  An edit to a task, or to the library code it calls, is a
  miss; an edit elsewhere (another task's module, a flow, the command line) is not.

The output of a step lives in `$OTPIPE_HOME/artifacts/<step>/<digest>/`, and Prefect's
cache record of it (the returned path) is stored *inside* that folder.  So one key
serves three purposes: a rerun with unchanged code and inputs is a cache hit; any
change to the data, the config or the code the step runs is a miss; and a deleted
output takes its cache record with it, so it is rebuilt rather than trusted.

Sources are read once per process, when a key is first needed: a long run keys its
steps on the code it started with, even if files are edited meanwhile.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import json
import os
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import otpipe
from otpipe import workspace
from otpipe.io import path_digest

# The packages whose code a key covers: the library and these tasks (not the flows,
# which only order tasks, nor the command line).
CODE_ROOTS = (Path(otpipe.__file__).resolve().parent, Path(__file__).resolve().parent)
RECORD_NAME = ".prefect-result"  # Prefect's cache record, inside the step's output folder
# Libraries whose version can change a step's numbers.
NUMERIC_LIBRARIES = (
    "jax",
    "jaxlib",
    "ott-jax",
    "flax",
    "optax",
    "numpy",
    "scipy",
    "mujoco",
    "gymnasium",
    "polars",
    "pyarrow",
)


# ---------------------------------------------------------------- the library's code


@dataclasses.dataclass(frozen=True)
class LibraryCode:
    """Packages as they are on disk (`otpipe` and `tasks` by default): per module its file,
    the sha256 of its bytes and the modules of these packages it imports anywhere in its
    body (function-local imports too)."""

    roots: tuple[Path, ...]
    modules: dict[str, tuple[Path, str]]
    imports: dict[str, frozenset[str]]

    @classmethod
    def read(cls, roots: Iterable[Path] = CODE_ROOTS) -> LibraryCode:
        roots, files = tuple(roots), {}
        for root in roots:
            for file in sorted(root.rglob("*.py")):
                parts = file.relative_to(root.parent).with_suffix("").parts
                files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = file
        modules, imports = {}, {}
        for name, file in files.items():
            source = file.read_bytes()
            modules[name] = (file, hashlib.sha256(source).hexdigest())
            found = cls._imported_names(name, ast.parse(source, str(file)), file.name == "__init__.py")
            imports[name] = frozenset(n for n in found if n in files)
        return cls(roots, modules, imports)

    @classmethod
    def _imported_names(cls, module: str, tree: ast.AST, is_package: bool) -> set[str]:
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = cls._absolute(module, node.module, node.level, is_package)
                found.add(base)
                found.update(f"{base}.{alias.name}" for alias in node.names)  # submodules, if they are
        return found

    @staticmethod
    def _absolute(module: str, name: str | None, level: int, is_package: bool) -> str:
        if not level:
            return name or ""
        parts = module.split(".")
        parts = parts if is_package else parts[:-1]
        parts = parts[: len(parts) - (level - 1)]
        return ".".join(parts + ([name] if name else []))

    def closure(self, modules: Iterable[str]) -> set[str]:
        """`modules`, what they import, transitively, and the packages above each."""
        todo, seen = list(modules), set()
        while todo:
            name = todo.pop()
            if name in seen:
                continue
            if name not in self.modules:
                raise KeyError(f"{name}: not a module of {', '.join(r.name for r in self.roots)}")
            seen.add(name)
            parents = [".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)]
            todo.extend(self.imports[name] | set(parents))
        return seen

    def digest(self, modules: Iterable[str]) -> str:
        """Digest of the closure's sources and of its packages' data files."""
        h = hashlib.sha256()
        for name in sorted(self.closure(modules)):
            file, sha = self.modules[name]
            h.update(f"{name}:{sha}\n".encode())
            if file.name == "__init__.py":  # a package: its data files too (weights, tables)
                for data in package_data(file.parent):
                    h.update(f"{name}/{data.relative_to(file.parent).as_posix()}:{path_digest(data)}\n".encode())
        return h.hexdigest()


def package_data(package: Path) -> list[Path]:
    """A package's data files: its own and those in its data folders (`policies/replay/hopper/`),
    not those of the packages inside it, which are digested as modules of their own."""
    found = []
    for folder, subfolders, files in os.walk(package):
        subfolders[:] = [d for d in subfolders if d != "__pycache__" and not (Path(folder, d, "__init__.py")).exists()]
        found += [Path(folder, f) for f in files if Path(f).suffix not in (".py", ".pyc")]
    return sorted(found)


_read_lock = threading.Lock()


@functools.cache
def _library_code() -> LibraryCode:
    return LibraryCode.read()


def library_code() -> LibraryCode:
    """The code as first read by this process (tasks in threads ask at once: read it once)."""
    with _read_lock:
        return _library_code()


@functools.cache
def library_versions() -> dict[str, str]:
    versions = {}
    for name in NUMERIC_LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


@functools.cache
def code_digest(modules: tuple[str, ...]) -> str:
    payload = json.dumps({"code": library_code().digest(modules), "versions": library_versions()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


# ---------------------------------------------------------------- inputs


def describe(value: Any) -> Any:
    """A JSON-able stand-in for an input: paths by content, configs by their fields."""
    if isinstance(value, os.PathLike):
        return {"path_digest": path_digest(value)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"config": type(value).__qualname__, "fields": describe(dataclasses.asdict(value))}
    if hasattr(value, "model_dump"):  # a pydantic model
        return {"config": type(value).__qualname__, "fields": describe(value.model_dump(mode="json"))}
    if isinstance(value, dict):
        return {str(k): describe(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [describe(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True)
class Step:
    """A cached step: its name (the artifacts subfolder), the modules whose closure it runs and
    the signature of its inputs (so that an input left at its default keys as if given)."""

    name: str
    code: tuple[str, ...]
    signature: inspect.Signature

    def bind(self, *args, **kwargs) -> dict[str, Any]:
        bound = self.signature.bind(*args, **kwargs)
        bound.apply_defaults()
        return dict(bound.arguments)

    def digest(self, inputs: dict[str, Any]) -> str:
        inputs = self.bind(**inputs)
        payload = json.dumps(
            {"step": self.name, "code": code_digest(self.code), "inputs": describe(inputs)}, sort_keys=True, default=str
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:24]

    def output_dir(self, inputs: dict[str, Any]) -> Path:
        return workspace.home() / "artifacts" / self.name / self.digest(inputs)


# ---------------------------------------------------------------- the Prefect side


def _cache_policy_class():
    from prefect.cache_policies import CachePolicy

    @dataclasses.dataclass
    class StepCache(CachePolicy):
        """Prefect's cache key of a `Step`: the path of its record inside its output folder."""

        step: Step | None = None

        def compute_key(self, task_ctx, inputs, flow_parameters, **kwargs) -> str:
            return str(self.step.output_dir(inputs) / RECORD_NAME)

    return StepCache


def cached_step(name: str, **task_options) -> Callable:
    """A Prefect task that runs `fn(out, **inputs)` with `out` its output folder.

    The import closure of the module that defines `fn` is part of the key, so a task
    module should import only what its tasks run.  `fn` makes
    `out` (atomically) and returns what the flow passes on (a path); it is called
    only on a cache miss, so it may assume nothing is cached,
    but should continue what a killed run left in `out` (training resumes).
    `task.fn(**inputs)` runs the step without Prefect, as the tests do.
    """
    from prefect import task

    def decorate(fn: Callable) -> Callable:
        signature = inspect.signature(fn)
        if next(iter(signature.parameters)) != "out":
            raise TypeError(f"{fn.__qualname__}: a cached step's first parameter is its output folder, `out`")
        inputs_signature = signature.replace(parameters=list(signature.parameters.values())[1:])
        step = Step(name, (fn.__module__,), inputs_signature)
        policy = _cache_policy_class()(step=step)

        @functools.wraps(fn)
        def run(*args, **kwargs):
            inputs = step.bind(*args, **kwargs)
            return fn(step.output_dir(inputs), **inputs)

        run.__signature__ = inputs_signature
        del run.__wrapped__  # Prefect reads the signature above, not fn's
        run.step = step
        return task(
            name=name,
            cache_policy=policy,
            persist_result=True,
            result_serializer="json",
            # Keys are absolute paths under $OTPIPE_HOME, whatever it is when the step runs.
            result_storage=Path("/"),
            **task_options,
        )(run)

    return decorate
