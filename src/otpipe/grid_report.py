"""The benchmark grid's report: the published tables' layout with otpipe's cells beside them.

`grid_results` (what the grid flow collects, a JSON-able dict) goes in:

    {"grid": name, "budget": text, "config": {...}, "cells": [
        {"dataset": "hopper-medium", "published_as": "hopper-medium-v2", "behaviour": 55.1,
         "transitions": 200000, "episodes": 410,
         "methods": {"iql+ot": {"scores": [..per seed..], "curves": {"seed0": [[step, score], ...]},
                                "episode_lengths": {"seed0": [1000, 13, ...]},  # the final episodes'
                                "label_quality": {...} | None, "train_s": 1234.0, "error": None}}}]}

and out come markdown tables (one per published table: a row per dataset, per column
otpipe's `mean ± std (n)` and the published number, a totals row over the datasets
where both exist, and for tables with `iql+true` and `iql+ot` the ratio of their totals),
the dataset's own behaviour score beside each row, a grouped bar figure (otpipe's
means with their seeds' spread, published numbers marked) and the score curves of the
methods evaluated during training.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from otpipe.families import family_of_name
from otpipe.io import atomic_path, write_text_atomic
from otpipe.published import Published, Table, load_published, method_id

RATIO = ("iql+ot", "iql+true")  # the report's headline: IQL+OT's total over IQL on true rewards
# A locomotion episode that ends this soon after its reset is a fall before the policy got
# going (D4RL's locomotion episodes run to 1000 steps unless they fall).
START_STEPS = 50


def _mean_std(scores: Sequence[float]) -> tuple[float, float] | None:
    scores = [float(s) for s in scores if s is not None and math.isfinite(float(s))]
    if not scores:
        return None
    return float(np.mean(scores)), float(np.std(scores))


def _cell_methods(cell: Mapping) -> dict[str, Mapping]:
    """A cell's methods keyed by their published id (`demodice+none` -> `demodice`)."""
    return {method_id(name): result for name, result in cell["methods"].items()}


def method_cell(result: Mapping | None) -> str:
    if result is None:
        return "not run"
    if result.get("error"):
        return "failed"
    stats = _mean_std(result["scores"])
    return "-" if stats is None else f"{stats[0]:.1f} ± {stats[1]:.1f} ({len(result['scores'])})"


def _published(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def table_markdown(table: Table, cells: Sequence[Mapping]) -> str:
    """One published table, each column as `otpipe | published`, then totals (and a ratio)."""
    header = ["dataset", "behaviour"] + [f"{c} {side}" for c in table.columns for side in ("(otpipe)", "(published)")]
    lines = [f"#### {table.title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    totals = {c: [0.0, 0.0, 0] for c in table.columns}  # otpipe sum, published sum, datasets counted
    shown = 0
    for cell in cells:
        row = table.rows.get(cell["published_as"])
        if row is None:
            continue
        shown += 1
        methods = _cell_methods(cell)
        behaviour = cell.get("behaviour")
        out = [cell["dataset"], "-" if behaviour is None else f"{behaviour:.1f}"]
        for column in table.columns:
            result, published = methods.get(column), row.get(column)
            out += [method_cell(result), _published(published)]
            stats = None if result is None or result.get("error") else _mean_std(result["scores"])
            if stats is not None and published is not None:
                totals[column][0] += stats[0]
                totals[column][1] += published
                totals[column][2] += 1
        lines.append("| " + " | ".join(out) + " |")
    if not shown:
        return ""
    total_row = ["total (datasets with both)", ""]
    for column in table.columns:
        mine, theirs, n = totals[column]
        total_row += [f"{mine:.1f} ({n})" if n else "-", f"{theirs:.1f}" if n else "-"]
    lines.append("| " + " | ".join(total_row) + " |")
    if set(RATIO) <= set(table.columns):
        a, b = totals[RATIO[0]], totals[RATIO[1]]
        if a[2] and b[2] and a[2] == b[2] and b[0] and b[1]:
            lines += [
                "",
                f"IQL+OT total / IQL (true rewards) total: otpipe {a[0] / b[0]:.3f}, published {a[1] / b[1]:.3f} "
                f"(over the {a[2]} datasets where both columns exist)",
            ]
    return "\n".join(lines) + "\n"


def shown_cells(table: Table, cells: Sequence[Mapping]) -> set[tuple[str, str]]:
    """The (dataset, method id) pairs `table_markdown` puts in a table: its columns, on the
    datasets it has a published row for."""
    return {(c["dataset"], column) for c in cells if c["published_as"] in table.rows for column in table.columns}


def other_methods_markdown(
    cells: Sequence[Mapping], shown: set[tuple[str, str]], lacking: Mapping[str, Sequence[str]] | None = None
) -> str:
    """The cells no rendered table shows, otpipe's numbers only: optional rows, and the
    methods on a dataset that a table has no published row for (medium-replay's 10-demo
    and TD3+BC cells: the report's tables 4, 6 and 7 have no medium-replay rows).

    With `lacking` (dataset -> the config's methods its row has not made; known when the
    report was given the config) a method the row's config does not have is `-`, not
    `not run`: the AntMaze rows have no TD3+BC."""
    hidden = {
        (c["dataset"], name) for c in cells for name in c["methods"] if (c["dataset"], method_id(name)) not in shown
    }
    if not hidden:
        return ""
    names = sorted({name for _, name in hidden})
    lines = [
        "#### Cells no published table shows (otpipe's numbers only; `above`: in a table above)",
        "",
        "| dataset | " + " | ".join(names) + " |",
        "|" + "---|" * (len(names) + 1),
    ]
    for cell in cells:
        if not any(dataset == cell["dataset"] for dataset, _ in hidden):
            continue
        in_a_table = {n for n in cell["methods"] if (cell["dataset"], n) not in hidden}
        not_configured = (
            set() if lacking is None else set(names) - set(cell["methods"]) - set(lacking.get(cell["dataset"], ()))
        )
        row = [
            "above" if n in in_a_table else "-" if n in not_configured else method_cell(cell["methods"].get(n))
            for n in names
        ]
        lines.append("| " + " | ".join([cell["dataset"], *row]) + " |")
    return "\n".join(lines) + "\n"


def mean_curve(curves: Mapping[str, Sequence]) -> list[tuple[int, float]]:
    """The seeds' mean score at each evaluation step every seed has."""
    by_seed = [dict((int(step), float(score)) for step, score in points) for points in curves.values()]
    if not by_seed:
        return []
    steps = sorted(set.intersection(*(set(points) for points in by_seed)))
    return [(step, float(np.mean([points[step] for points in by_seed]))) for step in steps]


def convergence_markdown(cells: Sequence[Mapping], learner: str = RATIO[1]) -> str:
    """Per dataset, does `learner` (IQL on true rewards) reach the dataset's behaviour score?

    A learner that stays below the data it learns from is not converged, and a row where
    OT labels "beat" it tests nothing about the labels; this section says which rows do.
    Reached: the seeds' final mean (the final evaluation's episodes) is at least the
    behaviour score; "during training only" where only the seeds' mean at some evaluation
    during training was (a few episodes each: noisier, and not the policy the table scores).
    """
    rows = []
    for cell in cells:
        result = _cell_methods(cell).get(learner)
        behaviour = cell.get("behaviour")
        if not result or result.get("error") or behaviour is None:
            continue
        final = _mean_std(result["scores"])
        curve = mean_curve(result.get("curves") or {})
        first = next((step for step, score in curve if score >= behaviour), None)
        best = max(curve, key=lambda point: point[1], default=None)
        if final is not None and final[0] >= behaviour:
            reached = "yes"
        else:
            reached = "**no**" if first is None else "during training only"
        rows.append(
            [
                cell["dataset"],
                f"{behaviour:.1f}",
                "-" if final is None else f"{final[0]:.1f}",
                "-" if best is None else f"{best[1]:.1f} at {best[0]:,}",
                "-" if first is None else f"{first:,}",
                reached,
            ]
        )
    if not rows:
        return ""
    reached = sum(row[-1] == "yes" for row in rows)
    lines = [
        f"#### Does {learner} reach the dataset's behaviour score?",
        "",
        f"{learner}'s final score reached it on {reached} of {len(rows)} datasets. Where it does not, it has "
        "not learnt, at this budget, even what its data already does, and that row's comparison of labels "
        "against true rewards says nothing.",
        "",
        "| dataset | behaviour | final (mean of seeds) | best evaluation during training (at updates) "
        "| first evaluation at or above behaviour (updates) | reached |",
        "|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def late_range(curves: Mapping[str, Sequence]) -> tuple[float, float, int] | None:
    """(lowest, highest, count) of every seed's evaluations in the second half of its
    training (the steps past half of the last evaluated step), or None without curves."""
    points = [(int(step), float(score)) for seed in curves.values() for step, score in seed]
    if not points:
        return None
    half = max(step for step, _ in points) / 2
    late = [score for step, score in points if step > half]
    return min(late), max(late), len(late)


def steadiness_markdown(cells: Sequence[Mapping]) -> str:
    """Per dataset and method, how far the evaluations during training's second half
    range over all seeds. A final score is one draw from the policies training passes
    through: where that range is wide (walker2d's DemoDICE swings 4 to 66), the final mean
    of two seeds says little, and a gap to a published number as wide says nothing."""
    names = list(dict.fromkeys(name for c in cells for name in c["methods"]))
    rows = []
    for cell in cells:
        ranges = {name: late_range(r.get("curves") or {}) for name, r in cell["methods"].items() if not r.get("error")}
        if not any(ranges.values()):
            continue
        out = [cell["dataset"]]
        for name in names:
            span = ranges.get(name)
            out.append("-" if span is None else f"{round(span[0]):d} to {round(span[1]):d} ({span[2]})")
        rows.append(out)
    return _dataset_section(
        "How steady are the scores? Evaluations in training's second half",
        "Lowest to highest normalized score of every seed's evaluations during the second half of "
        "its training (how many, all seeds together). A final score is one draw from this range: "
        "where it is wide, the policy still swings between updates, and so does the cell.",
        names,
        rows,
    )


def _dataset_section(title: str, intro: str, names: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A report section: its heading, a paragraph, and a table of a row per dataset (the
    dataset, then a cell per method in `names`); "" without rows."""
    if not rows:
        return ""
    lines = [f"#### {title}", "", intro, "", "| dataset | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows]) + "\n"


def start_falls_markdown(cells: Sequence[Mapping]) -> str:
    """Per locomotion dataset and method, how many of the final evaluation's episodes (all
    seeds) ended within `START_STEPS` of the reset. A seed that falls there scores near 0
    in that episode however well it walks once going, so a cell's low score may be a
    policy that cannot start (`python -m benchmarks.handover` tells: it lets another
    policy act the first steps). AntMaze episodes end at the goal: they are left out."""
    rows, names = [], []
    for cell in cells:
        if family_of_name(cell["dataset"]) != "locomotion":
            continue
        counts = {}
        for name, result in cell["methods"].items():
            lengths = [n for seed in (result.get("episode_lengths") or {}).values() for n in seed]
            if lengths and not result.get("error"):
                counts[name] = f"{sum(n <= START_STEPS for n in lengths)} of {len(lengths)}"
        if counts:
            names += [name for name in counts if name not in names]
            rows.append((cell["dataset"], counts))
    return _dataset_section(
        f"Do the final episodes fall at the start? Episodes that ended within {START_STEPS} steps",
        f"Of each cell's final evaluation episodes (all seeds), how many ended within {START_STEPS} "
        "steps of the reset: a fall before the policy got going, which scores near 0 however well "
        "the policy walks once going (`python -m benchmarks.handover RUN --starter OTHER` lets "
        "another policy act the first steps). `-`: no episode lengths recorded (older runs).",
        names,
        [[dataset] + [counts.get(name, "-") for name in names] for dataset, counts in rows],
    )


def grid_markdown(results: Mapping, published: Published, tables: Sequence[str]) -> str:
    cells = results["cells"]
    parts = [f"# Benchmark grid `{results['grid']}`", ""]
    if results.get("budget"):
        parts += [results["budget"].strip(), ""]
    parts += _runs_markdown(results)
    parts += [
        "Cells: otpipe's normalized score, mean ± std over seeds (number of seeds), beside the published "
        "number. `behaviour`: the dataset's own mean normalized episode score (AntMaze: the percentage of "
        "its collector episodes that reached the evaluation goal, within the evaluation's time limit where "
        "the data records when). Totals add the datasets where both "
        "otpipe's and the published number exist.",
        "",
    ]
    # IQL on the true rewards, and each variant of it a grid adds (AntMaze's temperature-1
    # cells), since each is the yardstick of its own labels' cells
    yardsticks = [RATIO[1]] + sorted({name for c in cells for name in c["methods"] if name.startswith(f"{RATIO[1]}@")})
    parts += [text for text in (convergence_markdown(cells, learner) for learner in yardsticks) if text]
    shown = set()
    for table_id in tables:
        table = published.tables[table_id]
        shown |= shown_cells(table, cells)
        text = table_markdown(table, cells)
        if text:
            parts += [text, f"Source: {published.sources[table.source].citation.strip()}", ""]
    # the config's methods each row still lacks, where the report was given the config
    lacking = (results.get("missing_methods") or {}) if results.get("grid_config") else None
    other = other_methods_markdown(cells, shown, lacking)
    if other:
        parts += [other]
    parts += [text for text in (steadiness_markdown(cells), start_falls_markdown(cells)) if text]
    failed = [(c["dataset"], name, r["error"]) for c in cells for name, r in c["methods"].items() if r.get("error")]
    if failed:
        parts += ["#### Failed cells", ""] + [f"- {d} {m}: {e}" for d, m, e in failed] + [""]
    failed_datasets = results.get("failed_datasets") or []
    if failed_datasets:
        parts += ["#### Datasets that failed before training (no cells)", ""]
        parts += [f"- {f['dataset']}: {f['error']}" for f in failed_datasets] + [""]
    return "\n".join(parts)


def _made_by(cells: Sequence[Mapping], methods: Mapping[str, Sequence[str]] | None) -> list[Mapping]:
    """The results of the cells a run made: all of `cells`, or with `methods` (dataset ->
    method names) only those."""
    return [c["methods"][name] for c in cells for name in _made_names(c, methods)]


def _made_names(cell: Mapping, methods: Mapping[str, Sequence[str]] | None) -> list[str]:
    """The names of the methods of `cell` that a run made (`methods` as for `_made_by`)."""
    return [name for name in cell["methods"] if methods is None or name in methods.get(cell["dataset"], ())]


def _row_share(cell: Mapping, methods: Mapping[str, Sequence[str]] | None, lacking: Sequence[str]) -> str:
    """A dataset a run held, with the methods it made where other runs made the row's
    others or the row still `lacking` some of its config's."""
    made = _made_names(cell, methods)
    if len(made) == len(cell["methods"]) and not lacking:
        return cell["dataset"]
    # named, not "all but" the others: a row still missing methods would read as complete
    return f"{cell['dataset']} ({', '.join(made)})"


def _runs_markdown(results: Mapping) -> list[str]:
    """Which runs made the cells (with their commits, wall times and training times), and what is missing."""
    lines = []
    lacking = results.get("missing_methods") or {}  # dataset -> its config's methods no run made
    for part in results.get("parts") or [results]:
        if part.get("date") or part.get("wall_s"):
            hours = f"{part['wall_s'] / 3600:.1f} h" if part.get("wall_s") else "time not recorded"
            if part.get("cpu_s"):
                # CPU hours well under the cores times the wall hours: the run waited for the CPU
                hours += f" (CPU {part['cpu_s'] / 3600:.1f} h)"
            cells = [c for c in results["cells"] if c["dataset"] in (part.get("datasets") or [c["dataset"]])]
            made = _made_by(cells, part.get("methods"))
            # the trainings' own time (`train_s`, which a cached rerun keeps)
            training_h = sum(r.get("train_s") or 0.0 for r in made) / 3600
            # A rerun's wall time is its own: the trainings it found in the cache cost it nothing.
            cached = sum(1 for r in made if r.get("cached"))
            reused = f" ({cached} of {len(made)} trainings found in the cache)" if cached else ""
            datasets = (
                f": {', '.join(_row_share(c, part.get('methods'), lacking.get(c['dataset'], ())) for c in cells)}"
                if part.get("datasets")
                else ""
            )
            lines.append(
                f"- run of {part.get('date', '?')}, commit {part.get('commit') or 'not recorded'}, wall {hours}"
                f"{reused}, trainings {training_h:.1f} h{datasets}"
            )
    lines += _total_line(results)
    if results.get("missing"):
        lines.append(f"- **not run yet**: {', '.join(results['missing'])}")
    if lacking:
        rows = "; ".join(f"{dataset} ({', '.join(names)})" for dataset, names in lacking.items())
        lines.append(f"- **methods not run yet**: {rows}")
    return (["Runs:", ""] + lines + [""] + _finishing_commands(results)) if lines else []


def _total_line(results: Mapping) -> list[str]:
    """The grid's time so far, where several runs were merged: their wall times (the sum
    `merge_results` keeps; a run that recorded none adds nothing, and the line says how
    many did not) and every cell's training time."""
    parts = results.get("parts") or []
    if len(parts) < 2:
        return []
    wall_h = (results.get("wall_s") or 0.0) / 3600
    unrecorded = sum(1 for part in parts if not part.get("wall_s"))
    unrecorded_text = f", {unrecorded} of them without a recorded time" if unrecorded else ""
    training_h = sum(r.get("train_s") or 0.0 for cell in results["cells"] for r in cell["methods"].values()) / 3600
    return [f"- **in all**: wall {wall_h:.1f} h over {len(parts)} runs{unrecorded_text}, trainings {training_h:.1f} h"]


def _finishing_commands(results: Mapping) -> list[str]:
    """The `otpipe grid` commands that run what the grid still lacks, a part each (with
    the config the report was given: `grid_config`)."""
    config = results.get("grid_config")
    lacking = results.get("missing_methods") or {}
    if not config or not (results.get("missing") or lacking):
        return []
    commands = [f"otpipe grid {config} --set 'only=[{dataset}]'" for dataset in results.get("missing") or ()]
    commands += [
        f"otpipe grid {config} --set 'only=[{dataset}]' --set 'only_methods=[{', '.join(names)}]'"
        for dataset, names in lacking.items()
    ]
    return ["What is missing, a part each:", "", "```bash", *commands, "```", ""]


def write_grid_report(results: dict, tables: Sequence[str], report_dir: Path) -> list[Path]:
    """results.json, report.md, scores.png and (with evaluations during training) curves.png."""
    published = load_published()
    files = [
        write_text_atomic(report_dir / "results.json", json.dumps(results, indent=2, allow_nan=False) + "\n"),
        write_text_atomic(report_dir / "report.md", grid_markdown(results, published, tables)),
        plot_grid(results, published, tables, report_dir / "scores.png"),
    ]
    curves = plot_curves(results, report_dir / "curves.png")
    return files + ([curves] if curves else [])


# What a dataset's row shares between the parts that give it methods: the same data (its
# size and behaviour score, which a change of data moves) and the same budget.
ROW_KEYS = ("published_as", "transitions", "episodes", "behaviour", "steps", "seeds")


def merge_results(parts: Sequence[Mapping], names: Sequence[str] | None = None) -> dict:
    """One grid's results from several runs of it, each over some of its datasets (a grid
    too long for one sitting, run a few datasets at a time).

    The runs must be of the same grid. A dataset may come from several runs if each gives
    it other methods (a method too slow for its dataset's sitting runs in a later one) and
    they agree on its data and budget (`ROW_KEYS`); a method twice is refused. The merged
    record keeps, per run, its date, commit, wall time, run ids, budget and datasets
    (`parts`: a later run may give its datasets more updates, which its budget text and
    its cells' `steps` say).
    """
    if not parts:
        raise ValueError("no results to merge")
    names = list(names or [f"results {i + 1}" for i in range(len(parts))])
    # oldest first, whatever order the parts were named in (part-10.json sorts before
    # part-2.json): the run lines and budget texts read in that order
    names, parts = zip(*sorted(zip(names, parts), key=lambda named: named[1].get("date") or ""))
    first = parts[0]
    rows: dict[str, dict] = {}
    seen: dict[tuple[str, str], str] = {}
    for name, part in zip(names, parts):
        if part.get("grid") != first.get("grid"):
            raise ValueError(f"{name}: grid {part.get('grid')!r} is not {names[0]}'s {first.get('grid')!r}")
        for cell in part["cells"]:
            dataset = cell["dataset"]
            for method in cell["methods"]:
                if (dataset, method) in seen:
                    raise ValueError(
                        f"{name}: dataset {dataset!r}, method {method!r} is in {seen[dataset, method]} too"
                    )
                seen[dataset, method] = name
            if dataset not in rows:
                rows[dataset] = {**cell, "methods": dict(cell["methods"])}
                continue
            row = rows[dataset]
            for key in ROW_KEYS:
                if row.get(key) != cell.get(key):
                    raise ValueError(
                        f"{name}: dataset {dataset!r} has {key} {cell.get(key)!r}, another run gave it "
                        f"{row.get(key)!r}: the methods of one row must share its data and budget"
                    )
            row["methods"].update(cell["methods"])
    keys = ("date", "commit", "wall_s", "cpu_s", "mlflow_run_id", "prefect_flow_run_id", "budget")
    return {
        "grid": first["grid"],
        "budget": _budgets_text(parts),
        "tables": first.get("tables", []),
        "cells": list(rows.values()),
        "wall_s": sum(part.get("wall_s") or 0.0 for part in parts),
        "parts": [
            {
                "from": name,
                **{k: part.get(k) for k in keys},
                "datasets": [c["dataset"] for c in part["cells"]],
                # which cells it made: a row may take its methods from several runs
                "methods": {c["dataset"]: list(c["methods"]) for c in part["cells"]},
            }
            for name, part in zip(names, parts)
        ],
    }


def _budgets_text(parts: Sequence[Mapping]) -> str:
    """The runs' budget texts, each once; where they differ, each names the datasets whose
    runs it held, so that a reader knows which rows had which updates."""
    datasets: dict[str, list[str]] = {}
    for part in parts:
        names = datasets.setdefault(part.get("budget", ""), [])
        names += [c["dataset"] for c in part["cells"] if c["dataset"] not in names]
    if len(datasets) == 1:
        return next(iter(datasets))
    return "\n\n".join(f"Runs of {', '.join(names)}: {budget}" for budget, names in datasets.items())


# ---------------------------------------------------------------- figures


def _figure(n_panels: int, width: float = 4.2, height: float = 3.2):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(n_panels, 3)
    rows = max(1, math.ceil(n_panels / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n_panels:]:
        ax.set_visible(False)
    return plt, fig, list(axes.flat[:n_panels])


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def panel_methods(cells: Sequence[Mapping], published: Published, tables: Sequence[str]) -> list[list[str]]:
    """The methods each dataset's panel shows: those run on it or published for it, in the
    grid's order (a part that ran three methods on one dataset leaves the others' panels
    free of its empty slots)."""
    methods = list(dict.fromkeys(name for cell in cells for name in cell["methods"]))
    return [
        [
            name
            for name in methods
            if name in cell["methods"]
            or _published_for(published, tables, cell["published_as"], method_id(name)) is not None
        ]
        for cell in cells
    ]


def plot_grid(results: Mapping, published: Published, tables: Sequence[str], path: Path) -> Path:
    """Grouped bars per dataset: otpipe's mean with every seed as a dot, the published
    number of the first table that has the cell as a black tick, the behaviour score dashed.
    A method keeps its colour in every panel."""
    cells = results["cells"]
    methods = list(dict.fromkeys(name for cell in cells for name in cell["methods"]))
    shown = panel_methods(cells, published, tables)
    plt, fig, axes = _figure(len(cells), width=max(4.2, 0.55 * max(map(len, shown), default=0) + 1.5))
    for ax, cell, names in zip(axes, cells, shown):
        for i, name in enumerate(names):
            colour = plt.get_cmap("tab20")(methods.index(name) % 20)
            result = cell["methods"].get(name)
            stats = None if result is None or result.get("error") else _mean_std(result["scores"])
            if stats is not None:
                ax.bar(i, stats[0], color=colour, alpha=0.75)
                ax.scatter([i] * len(result["scores"]), result["scores"], color="k", s=8, zorder=3)
            mark = _published_for(published, tables, cell["published_as"], method_id(name))
            if mark is not None:
                ax.plot([i - 0.4, i + 0.4], [mark, mark], color="k", lw=2)
        if cell.get("behaviour") is not None:
            ax.axhline(cell["behaviour"], ls="--", color="grey", lw=1)
        ax.set_xticks(np.arange(len(names)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(cell["dataset"], fontsize=9)
        ax.set_ylabel("normalized score", fontsize=8)
    fig.suptitle("otpipe (bars, dots: seeds), published (black ticks), behaviour (dashed)", fontsize=9)
    return _save(plt, fig, path)


def _published_for(published: Published, tables: Sequence[str], dataset: str, method: str) -> float | None:
    for table_id in tables:
        table = published.tables[table_id]
        if method in table.columns and dataset in table.rows and table.rows[dataset].get(method) is not None:
            return table.rows[dataset][method]
    return None


def plot_curves(results: Mapping, path: Path, methods: Sequence[str] = RATIO) -> Path | None:
    """Score over updates (evaluations during training) of `methods`, a panel per dataset."""
    cells = [c for c in results["cells"] if any(_cell_methods(c).get(m, {}).get("curves") for m in methods)]
    if not cells:
        return None
    plt, fig, axes = _figure(len(cells))
    thousands = plt.FuncFormatter(_in_thousands)
    for ax, cell in zip(axes, cells):
        for i, name in enumerate(methods):
            result = _cell_methods(cell).get(name) or {}
            for j, points in enumerate((result.get("curves") or {}).values()):
                points = np.asarray(points, float)
                if len(points):
                    ax.plot(points[:, 0], points[:, 1], color=f"C{i}", alpha=0.8, label=name if j == 0 else None)
        if cell.get("behaviour") is not None:
            ax.axhline(cell["behaviour"], ls="--", color="grey", lw=1, label="behaviour")
        ax.set_title(cell["dataset"], fontsize=9)
        ax.set_xlabel("updates", fontsize=8)
        ax.xaxis.set_major_formatter(thousands)  # 200000 and its neighbours overlapped
        ax.set_ylabel("normalized score", fontsize=8)
        ax.legend(fontsize=7)
    return _save(plt, fig, path)


def _in_thousands(value: float, _position) -> str:
    return f"{value / 1000:g}k" if value else "0"
