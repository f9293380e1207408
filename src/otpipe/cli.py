"""The `otpipe` command line.

Errors a user can fix (bad files, bad names) print one line naming the file and the
problem and exit with status 2; nothing half-written is left behind because every
writer below is atomic.
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    DownloadColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)
from rich.table import Table

from otpipe.progress import ProgressLog, evaluation_note

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Reward-free offline RL by optimal transport.")
data_app = typer.Typer(no_args_is_help=True, help="Datasets: make, import, export, inspect.")
import_app = typer.Typer(no_args_is_help=True, help="Import a dataset from D4RL, Minari or Parquet logs.")
export_app = typer.Typer(no_args_is_help=True, help="Export a dataset to another ecosystem.")
policy_app = typer.Typer(no_args_is_help=True, help="Behaviour policies: train and evaluate.")
app.add_typer(data_app, name="data")
data_app.add_typer(import_app, name="import")
data_app.add_typer(export_app, name="export")
app.add_typer(policy_app, name="policy")
console = Console(stderr=True)


def fail(message: str) -> None:
    console.print(f"[bold red]error:[/] {message}", soft_wrap=True, highlight=False, markup=True)
    raise typer.Exit(2)


def one_line(err: BaseException) -> str:
    """An error's message on one line (a KeyError's without the quotes `str` adds)."""
    text = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
    return " ".join(str(text).split()) or type(err).__name__


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn the errors a user can act on into one line and exit status 2."""
    try:
        yield
    except (FileNotFoundError, FileExistsError, ValueError, KeyError, OSError, RuntimeError) as err:
        # (DatasetError is a ValueError; RuntimeError: download errors and the like)
        fail(escape(one_line(err)))


def print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=float) + "\n")


def dataset_family(dataset: Path):
    """(family, its settings, the meta) of the dataset folder: its `dataset.json` read as
    the command reads it anyway, so a missing or broken one fails here with the same error."""
    from otpipe.data.schema import read_meta
    from otpipe.families import SETTINGS, family_of_env

    meta = read_meta(dataset)
    family = family_of_env(meta.env_id)
    return family, SETTINGS[family], meta


def family_params(family: str, name: str, settings: dict, given: dict) -> dict:
    """`name`'s params: its dataset family's settings under the user's `--param`s, and a
    line saying which family settings apply, so that none is applied unseen."""
    applied = {key: value for key, value in settings.items() if key not in given}
    if applied:
        shown = ", ".join(f"{key}={value}" for key, value in applied.items())
        console.print(f"{family} settings for {name}: {shown} (a --param overrides)")
    return {**settings, **given}


class LineProgress:
    """Rich's `Progress` calls, answered with plain lines (`otpipe.progress.ProgressLog`).

    Off a terminal (a log file, CI, `nohup`) Rich draws no bar and a long command would
    print nothing until it ends; there each task prints done/total, rate and ETA at most
    every 30 s, and its last line.
    """

    def __init__(self, description: str, unit: str):
        self.description, self.unit = description, unit
        self.tasks: list[ProgressLog] = []

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def add_task(self, name: str, total: Optional[int] = None) -> int:
        print_line = lambda line: console.print(line, highlight=False, markup=False)  # noqa: E731
        self.tasks.append(ProgressLog(self.description, total, self.unit, log=print_line))
        return len(self.tasks) - 1

    def update(self, task: int, completed: Optional[int] = None, total: Optional[int] = None, note: str = "") -> None:
        log = self.tasks[task]
        if total is not None:
            log.total = total
        log.update(log.done if completed is None else completed, note)

    def advance(self, task: int, n: int) -> None:
        self.update(task, completed=self.tasks[task].done + n)


def step_progress(description: str, unit: str) -> Progress | LineProgress:
    if not console.is_terminal:
        return LineProgress(description, unit)
    return Progress(
        TextColumn(description),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )


# ---------------------------------------------------------------- data


@data_app.command("make")
def data_make(
    name: str = typer.Argument(
        ...,
        help="{hopper,halfcheetah,walker2d}-{random,medium,expert,medium-expert,medium-replay}, "
        "antmaze-{umaze,umaze-diverse,medium-play,medium-diverse,large-play,large-diverse}",
    ),
    out: Path = typer.Option(..., help="dataset folder to create"),
    transitions: Optional[int] = typer.Option(
        None, help="default: D4RL's size (1M; medium-expert 2M; medium-replay the run's steps to its medium policy)"
    ),
    seed: int = typer.Option(0),
    overwrite: bool = typer.Option(False, help="replace an existing folder"),
) -> None:
    """Roll out the shipped behaviour policies into a D4RL-style dataset."""
    from otpipe.data.generate import default_transitions, make_dataset

    with user_errors():
        total = transitions or default_transitions(name)
        with step_progress(f"making {name}", "transitions") as progress:
            task = progress.add_task(name, total=total)
            dataset = make_dataset(
                name,
                out,
                transitions=transitions,
                seed=seed,
                overwrite=overwrite,
                on_progress=lambda n: progress.advance(task, n),
            )
    console.print(f"wrote {dataset.meta.transitions:,} transitions in {dataset.meta.episodes:,} episodes to {out}")


@data_app.command("info")
def data_info(path: Path, as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """Episodes, transitions, dimensions and returns of a dataset."""
    from otpipe.data.info import dataset_info

    with user_errors():
        info = dataset_info(path)
    if as_json:
        print_json(info)
        return
    table = Table(title=f"{info['name']} ({info['env_id']})", show_header=False)
    for key in ("episodes", "transitions", "obs_dim", "act_dim", "terminals", "timeouts", "labelled"):
        table.add_row(
            key, f"{info[key]:,}" if isinstance(info[key], int) and not isinstance(info[key], bool) else str(info[key])
        )
    lengths = info["episode_length"]
    table.add_row("episode length", f"mean {lengths['mean']:.1f}  min {lengths['min']}  max {lengths['max']}")
    if info.get("goal_reaching"):
        reaching = info["goal_reaching"]
        table.add_row(
            "goal reaching",
            f"{reaching['reached_eval_goal']:.1%} of {reaching['collector_episodes']:,} collector episodes reach "
            f"the evaluation goal"
            + (
                f" ({reaching['reached_eval_goal_in_time']:.1%} within the evaluation's {reaching['time_limit']} steps)"
                if "reached_eval_goal_in_time" in reaching
                else ""
            )
            + f", {reaching['reached_own_goal']:.1%} their own",
        )
    if info["returns"]:
        r = info["returns"]
        table.add_row("return (true)", f"mean {r['mean']:.1f}  min {r['min']:.1f}  max {r['max']:.1f}")
    if info["normalized_returns"]:
        r = info["normalized_returns"]
        table.add_row("normalized (true)", f"mean {r['mean']:.1f}  min {r['min']:.1f}  max {r['max']:.1f}")
    if info["labels"]:
        labels = info["labels"]
        r = labels["return"]
        table.add_row(
            f"label return ({labels['labeller']})", f"mean {r['mean']:.1f}  min {r['min']:.1f}  max {r['max']:.1f}"
        )
        corr = [
            f"{k} {labels[f'{k}_correlation']:.3f}"
            for k in ("step", "return")
            if labels[f"{k}_correlation"] is not None
        ]
        if corr:
            table.add_row("label vs true corr.", "  ".join(corr))
    Console().print(table)


@data_app.command("experts")
def data_experts(
    dataset: Path,
    out: Path = typer.Option(..., help="the demo dataset folder to create"),
    top_k: int = typer.Option(1, "--top-k", help="how many of DATASET's best episodes"),
    rank_by: Optional[str] = typer.Option(
        None, help="return | antmaze (return / (1e-4 + |start x, y|)); default: the dataset family's"
    ),
    overwrite: bool = typer.Option(False),
) -> None:
    """Write DATASET's top-K episodes as a demo dataset (for `train --experts`, `label --experts`)."""
    from otpipe.data.experts import ExpertSpec, select_experts
    from otpipe.data.schema import read_dataset, write_dataset

    with user_errors():
        rank_by = rank_by or dataset_family(dataset)[1].rank_by
        experts = select_experts(read_dataset(dataset), ExpertSpec(top_k=top_k, rank_by=rank_by))
        write_dataset(out, experts.table, experts.meta, overwrite=overwrite)
    console.print(f"wrote {experts.meta.episodes} expert episodes ({experts.meta.transitions:,} transitions) to {out}")


def download_progress() -> Progress | LineProgress:
    if not console.is_terminal:
        return LineProgress("downloading", "bytes")
    return Progress(
        TextColumn("downloading"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )


@import_app.command("d4rl")
def import_d4rl_cmd(
    src: str = typer.Argument(
        ..., help="a local .hdf5, an http(s) URL, or a D4RL name like hopper-medium-v2 or antmaze-umaze-v2"
    ),
    out: Path = typer.Option(...),
    env: Optional[str] = typer.Option(None, help="gymnasium env id (inferred from a D4RL name)"),
    sha256: Optional[str] = typer.Option(None, help="expected sha256 of the HDF5 file"),
    overwrite: bool = typer.Option(False),
) -> None:
    """Import a D4RL HDF5 file (downloading it, resumably, when it is remote)."""
    from otpipe.data.d4rl import import_d4rl

    with user_errors(), download_progress() as progress:
        task = progress.add_task("download", total=None)
        dataset = import_d4rl(
            src,
            out,
            env_id=env,
            sha256=sha256,
            overwrite=overwrite,
            progress=lambda done, total: progress.update(task, completed=done, total=total),
        )
    console.print(f"imported {dataset.meta.transitions:,} transitions in {dataset.meta.episodes:,} episodes to {out}")


@import_app.command("minari")
def import_minari_cmd(dataset_id: str, out: Path = typer.Option(...), overwrite: bool = typer.Option(False)) -> None:
    """Import a local Minari dataset (under $MINARI_DATASETS_PATH), AntMaze's D4RL/antmaze/* included."""
    from otpipe.data.minari_io import import_minari

    with user_errors():
        dataset = import_minari(dataset_id, out, overwrite=overwrite)
    console.print(f"imported {dataset.meta.transitions:,} transitions in {dataset.meta.episodes:,} episodes to {out}")


@import_app.command("logs")
def import_logs_cmd(
    path: str = typer.Argument(..., help="a folder or a glob of Parquet log files"),
    out: Path = typer.Option(...),
    env: Optional[str] = typer.Option(None, help="gymnasium env id, unless the files carry it"),
    overwrite: bool = typer.Option(False),
) -> None:
    """Import Parquet logs written in the otpipe data contract (rewards optional)."""
    from otpipe.data.logs import import_logs

    with user_errors():
        dataset = import_logs(path, out, env_id=env, overwrite=overwrite)
    console.print(f"imported {dataset.meta.transitions:,} transitions in {dataset.meta.episodes:,} episodes to {out}")


@export_app.command("minari")
def export_minari_cmd(
    path: Path, dataset_id: str = typer.Option(..., "--id"), overwrite: bool = typer.Option(False)
) -> None:
    """Export a (labelled) dataset as a local Minari dataset."""
    from otpipe.data.minari_io import export_minari

    with user_errors():
        export_minari(path, dataset_id, overwrite=overwrite)
    console.print(f"exported {path} as Minari dataset {dataset_id}")


# ---------------------------------------------------------------- label, train, evaluate


@app.command("label")
def label_cmd(
    dataset: Path,
    out: Path = typer.Option(..., help="labelled dataset folder to create"),
    method: str = typer.Option("ot", help="labeller: ot | true | uds | oril | pwil | seabo"),
    experts: str = typer.Option("1", help="K for the top-K episodes of DATASET, or a demo dataset folder"),
    param: list[str] = typer.Option(
        [], "--param", help="labeller parameter KEY=VALUE (a YAML value), e.g. --param epsilon=0.02"
    ),
    overwrite: bool = typer.Option(False),
) -> None:
    """Label DATASET's rewards against expert demonstrations."""
    from otpipe.labelling.label import label_dataset
    from otpipe.params import parse_assignments

    with user_errors():
        family, settings, _ = dataset_family(dataset)
        params = family_params(family, method, settings.labeller_params(method), parse_assignments(param, "--param"))
        with step_progress(f"labelling with {method}", "shards") as progress:
            bar = progress.add_task(method, total=None)
            labelled = label_dataset(
                dataset,
                out,
                method=method,
                experts=experts,
                params=params,
                rank_by=settings.rank_by,
                overwrite=overwrite,
                on_shard=lambda done, total: progress.update(bar, completed=done, total=total),
            )
    quality = labelled.meta.extra.get("label_quality") or {}
    console.print(f"labelled {labelled.meta.transitions:,} transitions with {method} into {out}")
    corr = {k: quality.get(f"{k}_correlation") for k in ("step", "return")}
    if any(v is not None for v in corr.values()):  # undefined (None) with one episode or constant rewards
        shown = ", ".join(
            f"per {'episode return' if k == 'return' else k} {'-' if v is None else f'{v:.3f}'}"
            for k, v in corr.items()
        )
        console.print(f"correlation with the true rewards: {shown}")


@app.command("train")
def train_cmd(
    dataset: Path,
    out: Path = typer.Option(..., help="run folder (resumed if it holds checkpoints)"),
    algo: str = typer.Option("iql", help="iql | td3bc | bc | bc10 | demodice"),
    experts: Optional[Path] = typer.Option(
        None, help="expert demo dataset, for learners that read it besides DATASET (demodice)"
    ),
    steps: int = typer.Option(100_000),
    seed: int = typer.Option(0),
    param: list[str] = typer.Option(
        [], "--param", help="learner parameter KEY=VALUE (a YAML value), e.g. --param expectile=0.9"
    ),
    eval_every: Optional[int] = typer.Option(None, help="evaluate every N updates"),
    log_every: int = typer.Option(1000),
) -> None:
    """Train an offline learner on DATASET into a run folder.

    iql and td3bc train on a labelled DATASET, bc on expert demos as DATASET, bc10 on the
    best tenth of DATASET's episodes by true return, demodice on an unlabeled DATASET
    with --experts."""
    from otpipe.agents.train import train
    from otpipe.params import parse_assignments

    with user_errors():
        from otpipe.config import learner_config

        family, settings, meta = dataset_family(dataset)
        own = settings.learner_params((meta.labeller or {}).get("method", "none"), algo)
        params = family_params(family, algo, own, parse_assignments(param, "--param"))
        config = learner_config(algo, params, steps)  # typed: a bad value fails here, before any training
        with step_progress(f"training {algo}", "updates") as progress:
            task = progress.add_task(algo, total=steps)
            summary = train(
                dataset,
                out,
                algo=algo,
                steps=steps,
                seed=seed,
                config=config,
                eval_every=eval_every,
                log_every=log_every,
                experts_dir=experts,
                on_log=lambda rec: progress.update(task, completed=rec["step"], note=evaluation_note(rec)),
            )
    console.print(f"trained {algo} for {steps:,} updates ({summary.get('updates_per_s', 0):.0f}/s) into {out}")


@app.command("evaluate")
def evaluate_cmd(
    run_dir: Path,
    episodes: Optional[int] = typer.Option(None, help="default: 10 for locomotion, 100 for AntMaze"),
    seed: int = typer.Option(0),
    sample: bool = typer.Option(
        False, "--sample", help="act by a draw from the policy's Gaussian (IQL, DemoDICE), not its mean"
    ),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Roll a trained policy out in its MuJoCo env: mean/std return and normalized score."""
    from otpipe.agents.train import evaluate_run

    with user_errors():
        result = evaluate_run(run_dir, episodes=episodes, seed=seed, sampled=sample)
    if as_json:
        print_json(result.as_dict() | {"sampled": sample})
    else:
        Console().print(
            f"{run_dir}: return {result.mean_return:.1f} ± {result.std_return:.1f} "
            f"over {len(result.returns)} episodes{' of sampled actions' if sample else ''}, "
            f"normalized score {result.normalized_score:.1f} ± {result.normalized_std:.1f}"
        )


# ---------------------------------------------------------------- the pipeline


SET_HELP = "config override KEY=VALUE (dotted key, YAML value), e.g. --set steps=2000 --set labellers.ot.cost=cosine"


def _load_pipeline(config: Path, assignments: list[str]):
    """The validated pipeline config (every method's params typed) and its overrides,
    before Prefect or a server starts."""
    from otpipe.config import load_config, resolve_config
    from otpipe.params import parse_assignments

    overrides = parse_assignments(assignments)
    config_file = resolve_config(config)
    return config_file, load_config(config_file, overrides), overrides


@app.command("run")
def run_cmd(
    config: Path = typer.Argument(Path("conf/quickstart.yaml"), help="a pipeline config (conf/*.yaml)"),
    set_: list[str] = typer.Option([], "--set", help=SET_HELP),
) -> None:
    """Run the label-and-train flow once: every method of CONFIG on its dataset, then a table."""
    import time

    with user_errors():
        config_file, cfg, overrides = _load_pipeline(config, set_)
    from flows.label_and_train import label_and_train  # the flows package sets Prefect's and JAX's defaults first

    start = time.time()
    with user_errors():
        out = label_and_train(str(config_file), overrides)
    print_results(out["results"], time.time() - start, out["report"], out["behaviour_score"])


@app.command("grid")
def grid_cmd(
    config: Path = typer.Argument(Path("conf/grid-cpu.yaml"), help="a benchmark grid config (conf/grid-*.yaml)"),
    set_: list[str] = typer.Option(
        [], "--set", help="grid override KEY=VALUE, e.g. --set pipeline.steps=2000 --set include_optional=true"
    ),
) -> None:
    """Run the benchmark grid: every dataset x method x seed, then the published tables beside otpipe's."""
    from otpipe.config import load_grid, resolve_config
    from otpipe.params import parse_assignments

    with user_errors():
        overrides = parse_assignments(set_)
        config_file = resolve_config(config)
        load_grid(config_file, overrides)  # every dataset's pipeline checked before anything starts
    from flows.grid import benchmark_grid  # the flows package sets Prefect's and JAX's defaults first

    with user_errors():
        out = benchmark_grid(str(config_file), overrides)
    console.print(f"report: {out['report']} (results.json, scores.png, curves.png beside it)", soft_wrap=True)


@app.command("grid-report")
def grid_report_cmd(
    results: list[Path] = typer.Argument(..., help="results.json files of runs of one grid, each over some datasets"),
    out: Path = typer.Option(..., help="the report folder to write (report.md, results.json, scores.png, curves.png)"),
    config: Optional[Path] = typer.Option(None, help="the grid config: its datasets' order, and those not run yet"),
    readme: Optional[Path] = typer.Option(
        None, help="a markdown file (the README) whose '<!-- report: HEADING -->' blocks to rewrite from the report"
    ),
) -> None:
    r"""One report from several runs of a grid, each over some of its datasets.

    A grid too long for one sitting runs a few datasets at a time
    (`otpipe grid CONFIG --set 'only=\[hopper-medium]'`).
    """  # `\[`: the help is Rich markup, where `[hopper-medium]` would be a style tag
    from otpipe.grid_report import merge_results, write_grid_report

    with user_errors():
        parts = [json.loads(p.read_text()) for p in results]
        merged = merge_results(parts, [str(p) for p in results])
        tables = list(merged.get("tables") or [])
        if config is not None:
            from otpipe.config import load_grid, resolve_config

            grid = load_grid(resolve_config(config))
            if grid.name != merged["grid"]:
                raise ValueError(f"{config}: grid {grid.name!r}, but the results are of {merged['grid']!r}")
            tables = list(grid.tables)
            done = {c["dataset"]: c["methods"] for c in merged["cells"]}
            merged["missing"] = [d.name for d in grid.datasets if d.name not in done]
            lacking = {
                dataset.name: [m.name for m in pipeline.resolved() if m.name not in done[dataset.name]]
                for dataset, pipeline in grid.cells()
                if dataset.name in done
            }
            merged["missing_methods"] = {dataset: names for dataset, names in lacking.items() if names}
            merged["grid_config"] = str(config)  # for the commands that run what is missing
            # rows in the config's order, whichever order the parts ran in
            order = {d.name: i for i, d in enumerate(grid.datasets)}
            merged["cells"].sort(key=lambda c: order.get(c["dataset"], len(order)))
        write_grid_report(merged, tables, out)
        if readme is not None:
            from otpipe.report_blocks import sync_file

            blocks = sync_file(readme, (out / "report.md").read_text())
    console.print(f"report: {out / 'report.md'} ({len(merged['cells'])} datasets)", soft_wrap=True)
    if readme is not None:
        console.print(f"{readme}: {blocks} tables copied from the report", soft_wrap=True)


@app.command("relabel")
def relabel_cmd(
    config: Path = typer.Argument(Path("conf/quickstart.yaml"), help="the pipeline config whose inbox to take"),
    set_: list[str] = typer.Option([], "--set", help=SET_HELP),
    retrain: Optional[bool] = typer.Option(
        None, "--retrain/--no-retrain", help="train on the new version (default: relabel.retrain)"
    ),
) -> None:
    """Run the relabel flow once: the inbox's new files labelled into the next version."""
    with user_errors():
        config_file, cfg, overrides = _load_pipeline(config, set_)
        cfg.relabel_method()
    from flows.relabel import relabel  # the flows package sets Prefect's and JAX's defaults first

    with user_errors():
        print_json(relabel(str(config_file), overrides, retrain))


def print_results(results: list[dict], total_s: float, report: str, behaviour: float | None = None) -> None:
    from rich import box

    from otpipe.report import COLUMNS, LEGEND, result_rows

    table = Table(title=f"label-and-train ({total_s:.0f} s in all)", box=box.SIMPLE_HEAD, pad_edge=False)
    for column in COLUMNS:  # names whole; numbers may fold onto a second line at 80 columns
        table.add_column(
            column, justify="left" if column == "method" else "right", overflow="fold", no_wrap=column == "method"
        )
    for row in result_rows(results, behaviour):
        table.add_row(*row)
    out = Console(width=None if sys.stdout.isatty() else 100)  # a log file gets the table unwrapped
    out.print(table)
    out.print(LEGEND, highlight=False)
    out.print(f"report: {report} (plot: scores.png beside it); MLflow UI: make ui", soft_wrap=True, highlight=False)


# ---------------------------------------------------------------- logs (the relabel inbox)


logs_app = typer.Typer(no_args_is_help=True, help="New logs: into a pipeline's inbox, for the relabel flow.")
app.add_typer(logs_app, name="logs")
CONFIG_HELP = "the pipeline config whose inbox takes the logs"


@logs_app.command("push")
def logs_push(
    files: list[Path] = typer.Argument(..., help="Parquet log files in the data contract (rewards optional)"),
    config: Path = typer.Option(Path("conf/quickstart.yaml"), help=CONFIG_HELP),
    announce: bool = typer.Option(
        True, "--announce/--no-announce", help="emit otpipe.logs.arrived, which runs relabel/on-new-logs"
    ),
) -> None:
    """Copy log files into a pipeline's inbox (each appears whole or not at all) and announce them."""
    from otpipe.config import load_config
    from otpipe.relabel import pipeline_inbox

    with user_errors():
        cfg = load_config(config)
        inbox = pipeline_inbox(cfg)
        landed = inbox.push(files)
    console.print(f"pushed {len(landed)} files into {inbox.root}")
    if announce:
        from otpipe.events import emit_logs_arrived

        console.print(emit_logs_arrived(cfg.name, str(config.resolve()), [p.name for p in landed]), highlight=False)


@logs_app.command("watch")
def logs_watch(
    config: Path = typer.Option(Path("conf/quickstart.yaml"), help=CONFIG_HELP),
    interval: float = typer.Option(5.0, help="seconds between looks at the inbox"),
    once: bool = typer.Option(False, help="look twice, announce what settled, exit (for cron)"),
) -> None:
    """Announce files that other tools drop into a pipeline's inbox, once each has stopped changing."""
    import time

    from otpipe.config import load_config
    from otpipe.data.inbox import InboxWatcher
    from otpipe.events import emit_logs_arrived
    from otpipe.relabel import pipeline_inbox

    with user_errors():
        cfg = load_config(config)
    watcher = InboxWatcher(pipeline_inbox(cfg))
    console.print(f"watching {watcher.inbox.root} every {interval:g}s" + ("" if once else " (Ctrl-C to stop)"))
    watcher.poll()
    try:
        while True:
            time.sleep(interval)
            settled = watcher.poll()
            if settled:
                message = emit_logs_arrived(cfg.name, str(config.resolve()), [p.name for p in settled])
                console.print(f"{len(settled)} new: {', '.join(p.name for p in settled)}; {message}", highlight=False)
            if once:
                break
    except KeyboardInterrupt:
        pass


# ---------------------------------------------------------------- policies


@policy_app.command("train")
def policy_train(
    env: str = typer.Argument(..., help="hopper | halfcheetah | walker2d (or a gymnasium id)"),
    workdir: Path = typer.Option(..., help="run folder; an existing one is resumed"),
    steps: int = typer.Option(1_000_000, help="environment steps in total"),
    seed: int = typer.Option(0),
    eval_every: int = typer.Option(25_000),
    snapshot_every: int = typer.Option(10_000, help="keep the actor this often for medium-replay (0: never)"),
) -> None:
    """Train a SAC behaviour policy online, checkpointing so that a rerun resumes."""
    from otpipe.agents.online import OnlineConfig, train_online
    from otpipe.envs import env_info

    with user_errors():
        cfg = OnlineConfig(
            env_info(env).env_id, total_steps=steps, seed=seed, eval_every=eval_every, snapshot_every=snapshot_every
        )

    def show(record: dict) -> None:
        console.print(
            f"[bold]{cfg.env_id}[/] step {record['step']:>8,}  return {record['mean_return']:9.1f}  "
            f"score {record['normalized_score']:6.1f}  ({record['elapsed_s']:.0f}s)"
        )

    with user_errors():
        train_online(cfg, workdir, on_progress=show)


@policy_app.command("ship")
def policy_ship(
    workdir: Path = typer.Argument(..., help="a finished `otpipe policy train` folder"),
    family: str = typer.Option(..., help="hopper | halfcheetah | walker2d | antmaze"),
    level: str = typer.Option(..., help="expert | medium | controller (the AntMaze goal-reaching ant)"),
    out_dir: Optional[Path] = typer.Option(None, help="default: the package's policies folder"),
    command: str = typer.Option("", help="the training command, kept in the record"),
) -> None:
    """Pick the snapshot for a level, score it on 20 episodes and ship it with its record."""
    from otpipe import policies
    from otpipe.agents.behaviour import ship

    with user_errors():
        record = ship(workdir, family, level, out_dir or policies.POLICY_DIR, command)
    ev = record["evaluation"]
    console.print(f"{record['name']}: step {record['snapshot_step']:,}, normalized score {ev['normalized_score']:.1f}")


@policy_app.command("ship-replay")
def policy_ship_replay(
    workdir: Path = typer.Argument(..., help="an `otpipe policy train` folder that reached the medium step"),
    family: str = typer.Option(..., help="hopper | halfcheetah | walker2d"),
    end_step: Optional[int] = typer.Option(None, help="default: the shipped medium policy's step"),
    every: Optional[int] = typer.Option(None, help="ship a snapshot this often (default: every one the run kept)"),
    out_dir: Optional[Path] = typer.Option(None, help="default: the package's policies folder"),
    command: str = typer.Option("", help="the training command, kept in the record"),
) -> None:
    """Ship the run's actor snapshots up to its medium policy, for `data make <family>-medium-replay`."""
    from otpipe.agents.replay_ship import ship_replay

    with user_errors():
        record = ship_replay(workdir, family, out_dir, end_step=end_step, every=every, command=command)
    same = record["medium"]["same_as_shipped"]
    console.print(
        f"{family}-medium-replay: {len(record['snapshots'])} snapshots up to step {record['end_step']:,}; "
        f"ends at the shipped medium policy: {'yes' if same else 'no' if same is False else 'unknown'}"
    )


@policy_app.command("list")
def policy_list() -> None:
    """The shipped behaviour policies and their recorded 20-episode scores."""
    from otpipe import policies

    table = Table(title="shipped behaviour policies (deterministic, 20 episodes)")
    for column in ("name", "env", "SAC steps", "mean return", "normalized score", "target"):
        table.add_column(column)
    for name in policies.available():
        record = policies.training_record(name)
        ev = record.get("evaluation", {})
        target = record.get("target", {})
        table.add_row(
            name,
            record.get("env_id", "?"),
            f"{record.get('snapshot_step', 0):,}",
            f"{ev.get('mean_return', float('nan')):.1f}",
            f"{ev.get('normalized_score', float('nan')):.1f} ± {ev.get('normalized_std', float('nan')):.1f}",
            f"{target.get('min', '?')}..{target.get('max', '?')}",
        )
    Console().print(table)


@policy_app.command("evaluate")
def policy_evaluate(
    name: str = typer.Argument(..., help="a shipped policy such as hopper-expert, or a .safetensors path"),
    episodes: int = typer.Option(20),
    seed: int = typer.Option(0),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Mean return and normalized score of a behaviour policy's deterministic actions."""
    from otpipe import policies
    from otpipe.evaluation import evaluate
    from otpipe.nn.numpy_policy import load_sac_actor

    with user_errors():
        policy = load_sac_actor(name) if name.endswith(".safetensors") else policies.load(name)
        result = evaluate(policy.metadata["env_id"], policy.mean_action, episodes, seed)
    report = {"policy": name, **result.as_dict()}
    if as_json:
        print_json(report)
    else:
        Console().print(
            f"{name}: mean return {result.mean_return:.1f} ± {result.std_return:.1f} over {episodes} episodes, "
            f"normalized score {result.normalized_score:.1f}"
        )


def main(argv: list[str] | None = None) -> None:  # pragma: no cover
    from otpipe import stopping
    from otpipe.devices import use_cpu_cores_as_devices

    use_cpu_cores_as_devices()  # before anything imports JAX
    stopping.on_signals()  # Ctrl-C stops a flow's trainings too, at a checkpoint
    app(args=argv)


if __name__ == "__main__":  # pragma: no cover
    main()
