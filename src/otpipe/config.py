"""Typed pipeline configs read from `conf/*.yaml`, with dotted-key overrides.

A pipeline config says where the data comes from, how experts are chosen, which
(labeller, learner) pairs to run and how to evaluate them.  Loading one validates
all of it before any work starts: every method's labeller and learner params are
resolved into their typed configs (the labeller's and learner's own dataclasses,
whose defaults are the papers'), so a typo in `labellers.ot` fails at load, with
the key's path in the message, not after the dataset was generated.
`PipelineConfig.resolved()` gives the methods as `Method` records with those configs.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from otpipe.params import describe_errors, typed_config


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DatasetConfig(Strict):
    """Exactly one of `make` (a generated dataset) or `path` (an existing dataset folder).

    `family` picks the methods' family settings (`otpipe.families`); `auto` reads it
    from the generated name or the folder's env id (locomotion when neither tells).
    """

    make: str | None = None
    path: str | None = None
    transitions: int | None = None
    seed: int = 0
    family: Literal["auto", "locomotion", "antmaze"] = "auto"

    @model_validator(mode="after")
    def _one_source(self):
        if (self.make is None) == (self.path is None):
            raise ValueError("dataset: give exactly one of 'make' or 'path'")
        return self

    def resolved_family(self) -> str:
        from otpipe.families import family_of_dataset, family_of_name

        if self.family != "auto":
            return self.family
        if self.make is not None:
            return family_of_name(self.make)
        return family_of_dataset(self.path) or "locomotion"


class ExpertsConfig(Strict):
    """`top_k` episodes of the dataset, or every episode of the `demo` dataset."""

    top_k: int | None = Field(default=1, ge=1)
    demo: str | None = None
    rank_by: Literal["return", "antmaze"] = "return"

    def spec(self) -> str:
        return self.demo if self.demo else str(self.top_k)

    def describe(self) -> dict:
        """What a labelled dataset records of its experts."""
        return {"top_k": None if self.demo else self.top_k, "demo_path": self.demo, "rank_by": self.rank_by}


NO_LABELS = "none"  # the labeller of learners that read the experts directly (BC, DemoDICE)


class MethodConfig(Strict):
    labeller: str  # a name in `labelling.registry.LABELLERS`; `none` for learners that need no labels
    learner: str = "iql"
    # Over `labellers.<labeller>` / `learners.<learner>` for this pair alone: a labeller
    # may come with its own learner settings (SEABO trains IQL on its rewards unscaled).
    labeller_params: dict[str, Any] = Field(default_factory=dict)
    learner_params: dict[str, Any] = Field(default_factory=dict)
    # This method's experts instead of the pipeline's (`{top_k: 10}`), so one config
    # compares one demo with ten on the same data.
    experts: ExpertsConfig | None = None
    # Tells apart two settings of the same pair in one config: `iql+seabo@tuned`.
    variant: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_.-]+$")

    @property
    def name(self) -> str:
        pair = f"{self.learner}+{self.labeller}"
        return f"{pair}@{self.variant}" if self.variant else pair


@dataclasses.dataclass(frozen=True)
class Method:
    """A method of a loaded pipeline: its labeller and learner with their typed configs."""

    name: str
    labeller: str  # `none` for learners that read no labels
    labeller_config: Any  # the labeller's config dataclass; None for `true` and `none`
    learner: str
    learner_config: Any  # the learner's config dataclass
    experts: ExpertsConfig

    @property
    def labelled(self) -> bool:
        return self.labeller != NO_LABELS


class EvaluationConfig(Strict):
    """The final evaluation of every seed (`episodes` rollouts, seed `seed + training seed`)
    and, with `every`, evaluations during training every `every` updates of
    `episodes_during` rollouts each (a score curve; they cost rollouts, not updates)."""

    episodes: int = Field(default=10, ge=1)
    seed: int = 0
    every: int | None = Field(default=None, ge=1)
    episodes_during: int = Field(default=5, ge=1)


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
    methods: list[MethodConfig] = Field(default_factory=lambda: [MethodConfig(labeller="ot")], min_length=1)
    labellers: dict[str, dict[str, Any]] = Field(default_factory=dict)
    learners: dict[str, dict[str, Any]] = Field(default_factory=dict)
    steps: int = Field(default=100_000, ge=1)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    episodes_per_shard: int = Field(default=50, ge=1)
    evaluation: EvaluationConfig = EvaluationConfig()
    relabel: RelabelConfig = RelabelConfig()
    runner: RunnerConfig = RunnerConfig()
    _methods: tuple[Method, ...] = PrivateAttr(default=())
    _family: str = PrivateAttr(default="locomotion")

    @model_validator(mode="before")
    @classmethod
    def _family_defaults(cls, data: Any) -> Any:
        """Where the config does not say, the dataset family's expert ranking and number
        of evaluation episodes (the family's labeller and learner params come in `_resolve`)."""
        if not isinstance(data, dict) or not isinstance(data.get("dataset"), dict):
            return data  # the field validators say what is wrong
        from otpipe.families import SETTINGS

        try:
            family = SETTINGS[DatasetConfig.model_validate(data["dataset"]).resolved_family()]
        except ValueError:
            return data
        data = copy.deepcopy(data)
        for holder in [data] + [m for m in data.get("methods") or [] if isinstance(m, dict) and m.get("experts")]:
            experts = holder.setdefault("experts", {})
            if isinstance(experts, dict) and not experts.get("demo"):
                experts.setdefault("rank_by", family.rank_by)
        evaluation = data.setdefault("evaluation", {})
        if isinstance(evaluation, dict):
            evaluation.setdefault("episodes", family.eval_episodes)
        return data

    @property
    def family(self) -> str:
        """The dataset's family, found once when the config loads (a folder's is read from disk)."""
        return self._family

    @model_validator(mode="after")
    def _methods_resolve(self) -> PipelineConfig:
        names = [m.name for m in self.methods]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"methods: {repeated} listed more than once (give one a `variant` to run a pair twice)")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: {self.seeds} repeats a seed")
        from otpipe.agents.registry import LEARNERS
        from otpipe.labelling.registry import LABELLERS

        for key, known in (("labellers", LABELLERS), ("learners", LEARNERS)):
            unknown = sorted(set(getattr(self, key)) - set(known))
            if unknown:
                raise ValueError(f"{key}.{unknown[0]}: unknown; known: {sorted(known)}")
        self._family = self.dataset.resolved_family()
        self._methods = tuple(self._resolve(i, m) for i, m in enumerate(self.methods))
        if self.relabel.method is not None and self.relabel.method not in names:
            raise ValueError(f"relabel.method: no method {self.relabel.method!r} in {names}")
        return self

    def _resolve(self, index: int, method: MethodConfig) -> Method:
        from otpipe.agents.registry import check_labeller
        from otpipe.labelling.registry import LABELLERS, labeller_config

        where = f"methods[{index}] ({method.name}): "
        try:
            if method.labeller != NO_LABELS and method.labeller not in LABELLERS:
                raise ValueError(f"labeller: unknown {method.labeller!r}; known: {sorted(LABELLERS) + [NO_LABELS]}")
            check_labeller(method.learner, labelled=method.labeller != NO_LABELS)
            labeller = None
            if method.labeller != NO_LABELS:
                labeller = labeller_config(method.labeller, self.labeller_params(method))
            learner = learner_config(method.learner, self.learner_params(method), self.steps)
        except (ValueError, KeyError) as err:
            raise ValueError(where + str(err).strip("\"'")) from None
        return Method(method.name, method.labeller, labeller, method.learner, learner, method.experts or self.experts)

    def resolved(self) -> tuple[Method, ...]:
        """Every method with its typed labeller and learner configs (made at load)."""
        return self._methods

    def method(self, name: str) -> Method:
        return next(m for m in self._methods if m.name == name)

    def relabel_method(self) -> Method:
        """The method whose labels the relabel flow extends: `relabel.method`, or the first that labels."""
        wanted = self.relabel.method
        for method in self._methods:
            if (method.name == wanted) if wanted else method.labelled:
                if not method.labelled:
                    raise ValueError(f"relabel.method {method.name!r} has no labeller")
                return method
        raise ValueError("relabel: no method with a labeller")

    def labeller_params(self, method: MethodConfig) -> dict[str, Any]:
        """The family's settings < `labellers.<labeller>` < the method's own."""
        family = _family_settings(self.family)
        return {
            **family.labeller_params(method.labeller),
            **self.labellers.get(method.labeller, {}),
            **method.labeller_params,
        }

    def learner_params(self, method: MethodConfig) -> dict[str, Any]:
        """The family's settings (for this labeller) < `learners.<learner>` < the method's own."""
        family = _family_settings(self.family)
        return {
            **family.learner_params(method.labeller, method.learner),
            **self.learners.get(method.learner, {}),
            **method.learner_params,
        }


def _family_settings(family: str):
    from otpipe.families import SETTINGS

    return SETTINGS[family]


def learner_config(algo: str, params: dict[str, Any], steps: int) -> Any:
    """The typed config of learner `algo`: its paper defaults, `params` over them, and
    a learning-rate schedule horizon (`max_steps`, where it has one) of the run's steps."""
    from otpipe.agents.registry import config_class as learner_config_class

    config_class = learner_config_class(algo)
    params = dict(params)
    if "max_steps" in {f.name for f in dataclasses.fields(config_class)}:
        params.setdefault("max_steps", steps)
    return typed_config(config_class, params, where=f"learners.{algo}.")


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


DEFAULT_CONFIG = "conf/quickstart.yaml"
# A checkout's root, for configs named relative to it (`conf/...`) by a flow run whose
# working directory is elsewhere (a worker's); None for an installed package.
_CHECKOUT = Path(__file__).resolve().parents[2]
CHECKOUT_ROOT = _CHECKOUT if (_CHECKOUT / "conf").is_dir() else None


def resolve_config(config: str | Path) -> Path:
    """`config` as given, or relative to the checkout when the working directory lacks it."""
    path = Path(config)
    if path.is_absolute() or path.exists() or CHECKOUT_ROOT is None or not (CHECKOUT_ROOT / path).exists():
        return path
    return CHECKOUT_ROOT / path


def _read_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: config file not found") from None
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: invalid YAML ({' '.join(str(err).split())})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    return data


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> PipelineConfig:
    path = Path(path)
    data = _read_yaml(path)
    try:
        return PipelineConfig.model_validate(apply_overrides(data, overrides))
    except ValueError as err:  # pydantic's ValidationError is one; every field at fault, on one line
        raise ValueError(f"{path}: {describe_errors(err)}") from None


# ---------------------------------------------------------------- benchmark grids


class GridDataset(Strict):
    """One dataset of a grid: generated (`make`) or a folder (`path`), named like D4RL's.

    `published_as` is the row of the published tables it stands for (default
    `<name>-v2`); `overrides` are dotted pipeline-config keys for this dataset alone
    (say `{steps: 100000}`, or AntMaze's settings).
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    make: str | None = None
    path: str | None = None
    transitions: int | None = Field(default=None, ge=1)
    seed: int = 0
    published_as: str | None = None
    overrides: dict[str, Any] = Field(default_factory=dict)

    def published_name(self) -> str:
        return self.published_as or f"{self.name}-v2"


class GridConfig(Strict):
    """Datasets x methods x seeds: every dataset runs the same pipeline (`pipeline`, the
    fields of a pipeline config but `name` and `dataset`), its own `overrides` applied.

    `optional_methods` join `pipeline.methods` with `include_optional`.  `tables` are
    the published tables (ids in `otpipe/published.yaml`) the report renders in their
    layout, otpipe's cells beside the published ones; `budget` says in words what the
    grid's budget is and why (it goes into the report).  `only` names the datasets to run
    this time, a part of a grid too long for one sitting (`--set 'only=[hopper-medium]'`),
    each with its own overrides as the config gives them; the parts' results are merged
    by `otpipe grid-report`.  `only_methods` names methods (`iql+ot@10demos`,
    `demodice+none`) to run this time: each dataset run keeps those of its own methods,
    and one that has none of them is left out, so a method too slow for its row's sitting
    runs in a later one (`--set 'only=[hopper-medium]' --set 'only_methods=[demodice+none]'`).
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    budget: str = ""
    datasets: list[GridDataset] = Field(min_length=1)
    only: list[str] = Field(default_factory=list)
    only_methods: list[str] = Field(default_factory=list)
    pipeline: dict[str, Any] = Field(default_factory=dict)
    optional_methods: list[MethodConfig] = Field(default_factory=list)
    include_optional: bool = False
    tables: list[str] = Field(default_factory=list)
    runner: RunnerConfig = RunnerConfig()
    _cells: tuple[tuple[GridDataset, PipelineConfig], ...] = PrivateAttr(default=())

    @model_validator(mode="after")
    def _cells_resolve(self) -> GridConfig:
        names = [d.name for d in self.datasets]
        if len(set(names)) != len(names):
            raise ValueError(f"datasets: {names} repeats a name")
        if {"name", "dataset"} & set(self.pipeline):
            raise ValueError("pipeline: give the datasets under `datasets`, not `name` or `dataset`")
        unknown = [name for name in self.only if name not in names]
        if unknown:
            raise ValueError(f"only: {unknown[0]!r} is not one of the grid's datasets {names}")
        cells = []
        for i, d in enumerate(self.datasets):
            if self.only and d.name not in self.only:
                continue
            data = dict(self.pipeline)
            if self.include_optional:
                data["methods"] = list(data.get("methods", [])) + [
                    m.model_dump(exclude_defaults=True) for m in self.optional_methods
                ]
            data.update(
                name=f"{self.name}-{d.name}",
                dataset={"make": d.make, "path": d.path, "transitions": d.transitions, "seed": d.seed},
                runner=self.runner.model_dump(),
            )
            try:
                pipeline = PipelineConfig.model_validate(apply_overrides(data, d.overrides))
                if self.only_methods:
                    pipeline = _keep_methods(pipeline, self.only_methods)
            except ValueError as err:
                raise ValueError(f"datasets[{i}] ({d.name}): {describe_errors(err)}") from None
            if pipeline is not None:
                cells.append((d, pipeline))
        kept = {m.name for _, pipeline in cells for m in pipeline.methods}
        unknown = [name for name in self.only_methods if name not in kept]
        if unknown:
            raise ValueError(
                f"only_methods: {unknown[0]!r} is a method of none of the datasets to run"
                f"{' ' + str(self.only) if self.only else ''}"
            )
        self._cells = tuple(cells)
        from otpipe.published import load_published

        published = load_published()
        unknown = [t for t in self.tables if t not in published.tables]
        if unknown:
            raise ValueError(
                f"tables: {unknown[0]!r} is not a table of the published scores; known: {sorted(published.tables)}"
            )
        return self

    def cells(self) -> tuple[tuple[GridDataset, PipelineConfig], ...]:
        """Per dataset, its pipeline config (validated, every method's params typed)."""
        return self._cells


def _keep_methods(pipeline: PipelineConfig, names: list[str]) -> PipelineConfig | None:
    """`pipeline` with only its methods named in `names` (None if it has none of them)."""
    kept = [m for m in pipeline.methods if m.name in names]
    if not kept:
        return None
    return PipelineConfig.model_validate(
        {**pipeline.model_dump(exclude_unset=True), "methods": [m.model_dump(exclude_unset=True) for m in kept]}
    )


def load_grid(path: str | Path, overrides: dict[str, Any] | None = None) -> GridConfig:
    """A grid config from YAML, with dotted-key overrides (`pipeline.steps`, `include_optional`)."""
    path = Path(path)
    data = _read_yaml(path)
    try:
        return GridConfig.model_validate(apply_overrides(data, overrides))
    except ValueError as err:
        raise ValueError(f"{path}: {describe_errors(err)}") from None
