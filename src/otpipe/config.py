"""Typed pipeline configs read from `conf/*.yaml`, with dotted-key overrides.

A pipeline config says where the data comes from, how experts are chosen, which
(labeller, learner) pairs to run and how to evaluate them.  Labeller and learner
parameters are plain mappings validated by the labeller / learner they belong to,
so that adding a method needs no change here.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DatasetConfig(Strict):
    """Exactly one of `make` (a generated dataset) or `path` (an existing dataset folder)."""

    make: str | None = None
    path: str | None = None
    transitions: int | None = None
    seed: int = 0

    @model_validator(mode="after")
    def _one_source(self):
        if (self.make is None) == (self.path is None):
            raise ValueError("dataset: give exactly one of 'make' or 'path'")
        return self


class ExpertsConfig(Strict):
    """`top_k` episodes of the dataset, or every episode of the `demo` dataset."""

    top_k: int | None = 1
    demo: str | None = None
    rank_by: Literal["return", "antmaze"] = "return"

    def spec(self) -> str:
        return self.demo if self.demo else str(self.top_k)


NO_LABELS = "none"  # the labeller of learners that read the experts directly (BC, DemoDICE)


class MethodConfig(Strict):
    labeller: str  # a name in `labelling.registry.LABELLERS`; `none` for learners that need no labels
    learner: str = "iql"
    # Over `labellers.<labeller>` / `learners.<learner>` for this pair alone: a labeller
    # may come with its own learner settings (SEABO trains IQL on its rewards unscaled).
    labeller_params: dict[str, Any] = Field(default_factory=dict)
    learner_params: dict[str, Any] = Field(default_factory=dict)
    # Tells apart two settings of the same pair in one config: `iql+seabo@tuned`.
    variant: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_.-]+$")

    @property
    def name(self) -> str:
        pair = f"{self.learner}+{self.labeller}"
        return f"{pair}@{self.variant}" if self.variant else pair


class EvaluationConfig(Strict):
    episodes: int = 10
    seed: int = 0


class RelabelConfig(Strict):
    """New logs for this pipeline: where they land and how the `relabel` flow takes them.

    `inbox` defaults to `$OTPIPE_HOME/inbox/<name>`, `store` (the versioned labelled
    dataset) to `$OTPIPE_HOME/labelled/<name>/<labeller>`; `method` picks the
    (labeller, learner) pair by name (`iql+ot`), default the first that labels.
    An unreadable file younger than `settle_s` may still be being written: it waits.
    """

    inbox: str | None = None
    store: str | None = None
    method: str | None = None
    retrain: bool = False
    settle_s: float = 30.0


class RunnerConfig(Strict):
    """Where the label shards run (`tasks/runners.py`): `local` threads, or `dask`: the
    cluster at `address` (`tcp://host:8786`), or without one a LocalCluster of
    `workers` processes (default 2) on this machine."""

    kind: Literal["local", "dask"] = "local"
    address: str | None = None
    workers: int | None = Field(default=None, ge=1)


class PipelineConfig(Strict):
    name: str
    dataset: DatasetConfig
    experts: ExpertsConfig = ExpertsConfig()
    methods: list[MethodConfig] = Field(default_factory=lambda: [MethodConfig(labeller="ot")])
    labellers: dict[str, dict[str, Any]] = Field(default_factory=dict)
    learners: dict[str, dict[str, Any]] = Field(default_factory=dict)
    steps: int = 100_000
    seeds: list[int] = Field(default_factory=lambda: [0])
    episodes_per_shard: int = 50
    evaluation: EvaluationConfig = EvaluationConfig()
    relabel: RelabelConfig = RelabelConfig()
    runner: RunnerConfig = RunnerConfig()

    @model_validator(mode="after")
    def _method_names_unique(self) -> PipelineConfig:
        names = [m.name for m in self.methods]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"methods: {repeated} listed more than once (give one a `variant` to run a pair twice)")
        return self

    def relabel_method(self) -> MethodConfig:
        wanted = self.relabel.method
        for method in self.methods:
            if (method.name == wanted) if wanted else method.labeller != NO_LABELS:
                return method
        raise ValueError(f"relabel.method: no method {wanted!r} in {[m.name for m in self.methods]}" if wanted else "relabel: no method with a labeller")

    def labeller_params(self, method: MethodConfig) -> dict[str, Any]:
        return {**self.labellers.get(method.labeller, {}), **method.labeller_params}

    def learner_params(self, method: MethodConfig) -> dict[str, Any]:
        return {**self.learners.get(method.learner, {}), **method.learner_params}


def apply_overrides(data: dict, overrides: dict[str, Any] | None) -> dict:
    """`{"dataset.transitions": 5000}` sets `data["dataset"]["transitions"]`."""
    data = copy.deepcopy(data)
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {dotted!r}: {key!r} is not a mapping")
        node[leaf] = value
    return data


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> PipelineConfig:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: config file not found") from None
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: invalid YAML ({err})") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    try:
        return PipelineConfig.model_validate(apply_overrides(data, overrides))
    except Exception as err:  # pydantic's message lists every field at fault
        raise ValueError(f"{path}: {err}") from err
