"""The grid report from a small results file: published numbers beside the right cells."""

import pytest

from otpipe.grid_report import (
    convergence_markdown,
    grid_markdown,
    mean_curve,
    merge_results,
    panel_methods,
    plot_curves,
    plot_grid,
    start_falls_markdown,
    steadiness_markdown,
    table_markdown,
)
from otpipe.published import load_published


def cell(dataset, **methods):
    return {
        "dataset": dataset.removesuffix("-v2"),
        "published_as": dataset,
        "behaviour": 50.0,
        "methods": {name.replace("_", "+"): result for name, result in methods.items()},
    }


def ok(*scores, curves=None):
    return {"scores": list(scores), "error": None, "curves": curves or {}}


RESULTS = {
    "grid": "g",
    "budget": "two datasets, made up",
    "cells": [
        cell(
            "hopper-medium-v2",
            iql_true=ok(60.0, 70.0),
            iql_ot=ok(80.0, 84.0, curves={"seed0": [[10, 5.0], [20, 40.0]]}),
            iql_oril={"scores": [], "error": "training failed: boom"},
            demodice_none=ok(50.0, 52.0),
            iql_uds=ok(1.0, 3.0),
        ),
        cell("walker2d-medium-v2", iql_true=ok(70.0, 70.0), iql_ot=ok(60.0, 64.0)),
        cell("hopper-random-v2", iql_true=ok(5.0, 5.0)),  # not a row of the table
    ],
}


def test_cells_sit_beside_their_published_numbers_with_totals_and_the_ratio():
    table = load_published().tables["report-table1"]
    text = table_markdown(table, RESULTS["cells"])
    cells = [
        [c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")
    ]
    rows = {row[0]: row for row in cells}
    header = rows["dataset"]
    col = {name: i for i, name in enumerate(header)}
    hopper, walker = rows["hopper-medium"], rows["walker2d-medium"]
    assert hopper[col["iql+true (otpipe)"]] == "65.0 ± 5.0 (2)" and hopper[col["iql+true (published)"]] == "65.9"
    assert hopper[col["iql+ot (otpipe)"]] == "82.0 ± 2.0 (2)" and hopper[col["iql+ot (published)"]] == "72.2"
    assert hopper[col["iql+oril (otpipe)"]] == "failed" and hopper[col["iql+oril (published)"]] == "46.7"
    assert hopper[col["demodice (otpipe)"]] == "51.0 ± 1.0 (2)" and hopper[col["demodice (published)"]] == "54.8"
    assert walker[col["demodice (otpipe)"]] == "not run" and walker[col["iql+ot (published)"]] == "77.4"
    assert hopper[col["behaviour"]] == "50.0"
    assert "hopper-random" not in rows
    total = rows["total (datasets with both)"]
    assert total[col["iql+true (otpipe)"]] == "135.0 (2)" and total[col["iql+true (published)"]] == "143.7"
    assert total[col["iql+ot (otpipe)"]] == "144.0 (2)" and total[col["iql+ot (published)"]] == "149.6"
    assert "otpipe 1.067, published 1.041" in text  # 144 / 135 and 149.6 / 143.7


def test_the_report_has_every_table_other_methods_and_failures():
    published = load_published()
    text = grid_markdown(RESULTS, published, ["report-table1", "report-table4", "report-table7"])
    assert text.count("#### Table") == 3 and "two datasets, made up" in text
    assert "Cells no published table shows" in text and "iql+uds" in text and "2.0 ± 1.0 (2)" in text
    assert "- hopper-medium iql+oril: training failed: boom" in text
    assert "Source:" in text


def test_cells_on_a_dataset_a_table_has_no_row_for_are_shown_too():
    # Tables 4 and 7 have no medium-replay rows, the OTR/SEABO table has no 10-demo or TD3+BC column.
    replay = cell("hopper-medium-replay-v2", iql_true=ok(20.0, 24.0), iql_ot=ok(30.0, 34.0), td3bc_true=ok(40.0, 42.0))
    replay["methods"]["iql+ot@10demos"] = ok(10.0, 12.0)
    results = {**RESULTS, "cells": [*RESULTS["cells"], replay]}
    text = grid_markdown(results, load_published(), ["report-table4", "report-table7", "otr-seabo-locomotion"])
    other = text.split("#### Cells no published table shows")[1].split("####")[0]
    rows = {
        line.strip("|").split("|")[0].strip(): [c.strip() for c in line.strip().strip("|").split("|")]
        for line in other.splitlines()
        if line.startswith("| ")
    }
    header = rows["dataset"]
    assert header == ["dataset", "iql+ot@10demos", "iql+true", "td3bc+true"]
    assert rows["hopper-medium-replay"] == ["hopper-medium-replay", "11.0 ± 1.0 (2)", "above", "41.0 ± 1.0 (2)"]
    assert rows["hopper-random"] == ["hopper-random", "not run", "5.0 ± 0.0 (2)", "not run"]  # in no table at all
    assert "hopper-medium" not in rows and "walker2d-medium" not in rows  # all their cells are in tables above
    # Given the config, a method a row's config lacks is "-"; one it has, still to run, "not run".
    configured = {**results, "grid_config": "conf/grid.yaml", "missing_methods": {"hopper-random": ["td3bc+true"]}}
    other = grid_markdown(configured, load_published(), ["report-table4", "report-table7", "otr-seabo-locomotion"])
    random_row = next(
        line for line in other.split("#### Cells no published")[1].splitlines() if "hopper-random" in line
    )
    assert [c.strip() for c in random_row.strip().strip("|").split("|")] == [
        "hopper-random",
        "-",
        "5.0 ± 0.0 (2)",
        "not run",
    ]
    locomotion = text.split("#### Locomotion, 1 expert demo")[1].split("####")[0]
    replay_row = [line for line in locomotion.splitlines() if "medium-replay" in line]
    assert "22.0 ± 2.0 (2)" in replay_row[0] and "32.0 ± 2.0 (2)" in replay_row[0]  # in its table, not repeated


def test_the_mean_curve_keeps_the_steps_every_seed_has():
    curves = {"seed0": [[10, 40.0], [20, 50.0], [30, 70.0]], "seed1": [[10, 60.0], [20, 54.0]]}
    assert mean_curve(curves) == [(10, 50.0), (20, 52.0)]
    assert mean_curve({}) == []


def test_the_convergence_section_says_where_iql_on_true_rewards_reaches_the_behaviour_score():
    below = ok(40.0, 44.0, curves={"seed0": [[10, 30.0], [20, 45.0]], "seed1": [[10, 30.0], [20, 49.0]]})
    during = ok(48.0, 48.0, curves={"seed0": [[10, 52.0], [20, 48.0]], "seed1": [[10, 50.0], [20, 48.0]]})
    text = convergence_markdown(
        [
            cell("hopper-medium-v2", iql_true=below),  # behaviour 50: mean 47 at best
            cell("walker2d-medium-v2", iql_true=during),  # mean 51 at 10 updates, 48 at the end
            cell("hopper-random-v2", iql_true=ok(55.0, 51.0)),  # no curve: its final mean 53
            cell("halfcheetah-medium-v2", iql_ot=ok(60.0)),  # no IQL+true: no row
        ]
    )
    rows = {
        line.split("|")[1].strip(): [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.startswith("| ")
    }
    assert rows["hopper-medium"][1:] == ["50.0", "42.0", "47.0 at 20", "-", "**no**"]
    assert rows["walker2d-medium"][1:] == ["50.0", "48.0", "51.0 at 10", "10", "during training only"]
    assert rows["hopper-random"][-1] == "yes" and "halfcheetah-medium" not in rows
    assert "reached it on 1 of 3 datasets" in text
    assert "Does iql+true reach" in grid_markdown(RESULTS, load_published(), ["report-table1"])
    # A variant of IQL on the true rewards is the yardstick of its own cells: its own section.
    variant = {"grid": "g", "cells": [cell("antmaze-umaze-v0", iql_true=below, **{"iql_true@t1": ok(60.0)})]}
    text = grid_markdown(variant, load_published(), ["report-table1"])
    assert "Does iql+true reach" in text and "#### Does iql+true@t1 reach" in text
    assert "iql+true@t1's final score reached it on 1 of 1 datasets" in text


def test_the_steadiness_section_gives_the_range_of_the_late_evaluations_of_all_seeds():
    swinging = ok(
        20.0, 30.0, curves={"seed0": [[10, 90.0], [20, 4.0], [30, 60.0], [40, -2.4]], "seed1": [[20, 66.0], [40, 30.0]]}
    )
    steady = ok(50.0, curves={"seed0": [[10, 5.0], [20, 40.0], [30, 49.0], [40, 51.0]]})
    text = steadiness_markdown(
        [
            cell("walker2d-medium-v2", demodice_none=swinging, iql_true=steady),
            cell("hopper-medium-v2", iql_true=ok(60.0)),  # no curves: no row
            cell("hopper-random-v2", iql_true={"scores": [], "error": "boom", "curves": {"seed0": [[10, 1.0]]}}),
        ]
    )
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")
    ]
    assert rows[0] == ["dataset", "demodice+none", "iql+true"]
    # past half of the last evaluated step (40): steps 30 and 40 of seed 0, 40 of seed 1
    assert rows[1:] == [["walker2d-medium", "-2 to 60 (3)", "49 to 51 (2)"]]
    assert steadiness_markdown([cell("hopper-medium-v2", iql_true=ok(60.0))]) == ""
    curved = {"grid": "g", "cells": [cell("walker2d-medium-v2", iql_true=steady)]}
    assert "How steady are the scores?" in grid_markdown(curved, load_published(), ["report-table1"])


def test_each_datasets_panel_shows_the_methods_run_on_it_or_published_for_it():
    hopper, walker, random = panel_methods(RESULTS["cells"], load_published(), ["report-table1"])
    assert hopper == ["iql+true", "iql+ot", "iql+oril", "demodice+none", "iql+uds"]
    # walker2d-medium ran two methods; the table's other two are its published ticks alone
    assert walker == ["iql+true", "iql+ot", "iql+oril", "demodice+none"]
    assert random == ["iql+true"]  # no published row: what ran, nothing else


def test_figures_are_written(tmp_path):
    published = load_published()
    assert plot_grid(RESULTS, published, ["report-table1"], tmp_path / "scores.png").stat().st_size > 1000
    assert plot_curves(RESULTS, tmp_path / "curves.png").stat().st_size > 1000
    assert plot_curves({"cells": [cell("hopper-medium-v2", iql_true=ok(1.0))]}, tmp_path / "none.png") is None


def part(date, commit, *cells, wall_s=3600.0):
    return {
        "grid": "g",
        "budget": "b",
        "tables": ["report-table1"],
        "date": date,
        "commit": commit,
        "wall_s": wall_s,
        "cells": list(cells),
    }


def test_runs_over_some_datasets_each_merge_into_one_report():
    first = part("2026-12-16", "abc", cell("hopper-medium-v2", iql_true=ok(60.0, 70.0), iql_ot=ok(80.0, 84.0)))
    second = part("2026-12-17", "abc", cell("walker2d-medium-v2", iql_true=ok(70.0, 70.0), iql_ot=ok(60.0, 64.0)))
    first["cells"][0]["methods"]["iql+true"]["train_s"] = 5400.0  # the training time its cells took
    merged = merge_results([first, second], ["a.json", "b.json"])
    assert [c["dataset"] for c in merged["cells"]] == ["hopper-medium", "walker2d-medium"]
    assert merged["wall_s"] == 7200.0 and merged["tables"] == ["report-table1"]
    assert [p["datasets"] for p in merged["parts"]] == [["hopper-medium"], ["walker2d-medium"]]
    merged["missing"] = ["halfcheetah-medium"]
    text = grid_markdown(merged, load_published(), merged["tables"])
    assert "- run of 2026-12-16, commit abc, wall 1.0 h, trainings 1.5 h: hopper-medium" in text
    # A run that gave a row more methods is charged its own cells' trainings only.
    extra = part("2026-12-18", "def", cell("hopper-medium-v2", demodice=ok(50.0, 52.0)))
    extra["cells"][0]["methods"]["demodice"]["train_s"] = 1800.0
    three = grid_markdown(merge_results([first, second, extra]), load_published(), ["report-table1"])
    # Each of the row's runs names the methods it made.
    assert "commit abc, wall 1.0 h, trainings 1.5 h: hopper-medium (iql+true, iql+ot)\n" in three
    assert "commit def, wall 1.0 h, trainings 0.5 h: hopper-medium (demodice)\n" in three
    assert "trainings 0.0 h: walker2d-medium\n" in three  # a whole row from one run: its name alone
    # The grid's time so far: the runs' wall times summed, and every cell's training time.
    assert "- **in all**: wall 3.0 h over 3 runs, trainings 2.0 h\n" in three
    assert "**in all**" not in grid_markdown(merge_results([first]), load_published(), ["report-table1"])
    unrecorded_one = merge_results([first, {**second, "wall_s": None}])
    assert "- **in all**: wall 1.0 h over 2 runs, 1 of them without a recorded time, trainings 1.5 h\n" in (
        grid_markdown(unrecorded_one, load_published(), ["report-table1"])
    )
    most = part("2026-12-18", "def", cell("walker2d-medium-v2", demodice=ok(1.0)))
    assert "walker2d-medium (iql+true, iql+ot)\n" in grid_markdown(
        merge_results([first, second, most]), load_published(), ["report-table1"]
    )
    assert "**not run yet**: halfcheetah-medium" in text
    # A whole row from one run, but the config has methods the row still lacks: the run
    # line names what it made, and the report what is missing.
    merged["missing_methods"] = {"walker2d-medium": ["demodice"]}
    lacking = grid_markdown(merged, load_published(), merged["tables"])
    assert "trainings 0.0 h: walker2d-medium (iql+true, iql+ot)\n" in lacking
    assert "- **methods not run yet**: walker2d-medium (demodice)\n" in lacking
    # A rerun that found its trainings in the cache says so beside its (short) wall time.
    extra["cells"][0]["methods"]["demodice"]["cached"] = True
    rerun = grid_markdown(merge_results([first, second, extra]), load_published(), ["report-table1"])
    assert "commit def, wall 1.0 h (1 of 1 trainings found in the cache), trainings 0.5 h" in rerun
    # The runs are listed oldest first, whatever order they were merged in.
    backwards = grid_markdown(merge_results([extra, second, first]), load_published(), ["report-table1"])
    assert [line.split(",")[0] for line in backwards.splitlines() if line.startswith("- run of")] == [
        "- run of 2026-12-16",
        "- run of 2026-12-17",
        "- run of 2026-12-18",
    ]
    assert "commit abc, wall 1.0 h, trainings 1.5 h" in rerun
    # With its CPU time recorded, the line says it beside the wall time: an hour of wall on
    # 2 cores that used 0.5 h of CPU waited for the CPU most of that hour.
    busy = grid_markdown(merge_results([{**first, "cpu_s": 1800.0}]), load_published(), ["report-table1"])
    assert "commit abc, wall 1.0 h (CPU 0.5 h), trainings 1.5 h" in busy
    unrecorded = grid_markdown(merge_results([{**first, "wall_s": None}]), load_published(), ["report-table1"])
    assert "commit abc, wall time not recorded, trainings 1.5 h" in unrecorded
    # A later run may have another budget (more updates for its datasets): both are said,
    # each with the datasets it held; the same budget twice is said once.
    later = {**second, "budget": "b, 150k updates"}
    assert merge_results([first, later])["budget"] == (
        "Runs of hopper-medium: b\n\nRuns of walker2d-medium: b, 150k updates"
    )
    assert merge_results([first, second])["budget"] == "b"
    assert merge_results([later, first])["budget"].startswith("Runs of hopper-medium: b\n\n")  # oldest first
    # The same rows as one run over both datasets would give.
    whole = part("2026-12-16", "abc", *merged["cells"])
    table = load_published().tables["report-table1"]
    assert table_markdown(table, merged["cells"]) == table_markdown(table, whole["cells"])


@pytest.mark.parametrize(
    "change, message",
    [({"grid": "other"}, "grid 'other' is not a.json's 'g'"), ({}, "method 'iql\\+true' is in a.json too")],
)
def test_runs_of_other_grids_or_the_same_dataset_twice_are_refused(change, message):
    one = part("d", "c", cell("hopper-medium-v2", iql_true=ok(1.0)))
    other = {**one, **change} if change else one
    with pytest.raises(ValueError, match=message):
        merge_results([one, other], ["a.json", "b.json"])


def test_a_row_may_take_its_methods_from_several_runs_of_the_same_data():
    iql = part(
        "d1", "c1", cell("hopper-medium-v2", iql_true=ok(60.0, 70.0)), cell("walker2d-medium-v2", iql_true=ok(1.0))
    )
    dice = part("d2", "c2", cell("hopper-medium-v2", demodice_none=ok(50.0, 52.0)))
    merged = merge_results([iql, dice], ["a.json", "b.json"])
    assert [c["dataset"] for c in merged["cells"]] == ["hopper-medium", "walker2d-medium"]
    assert set(merged["cells"][0]["methods"]) == {"iql+true", "demodice+none"}
    assert [p["datasets"] for p in merged["parts"]] == [["hopper-medium", "walker2d-medium"], ["hopper-medium"]]
    assert set(iql["cells"][0]["methods"]) == {"iql+true"}  # the parts are not changed
    other_data = part("d2", "c2", {**cell("hopper-medium-v2", demodice_none=ok(50.0)), "behaviour": 48.0})
    with pytest.raises(
        ValueError, match="b.json: dataset 'hopper-medium' has behaviour 48.0, another run gave it 50.0"
    ):
        merge_results([iql, other_data], ["a.json", "b.json"])


def test_grid_report_command_writes_the_merged_report(tmp_path):
    import json
    import shlex

    from typer.testing import CliRunner

    from otpipe.cli import app
    from otpipe.config import load_grid
    from otpipe.params import parse_assignments

    files = []
    for i, c in enumerate(
        [cell("walker2d-medium-v2", iql_true=ok(1.0)), cell("hopper-medium-v2", iql_true=ok(60.0, 70.0))]
    ):
        files.append(tmp_path / f"r{i}.json")
        files[-1].write_text(json.dumps({**part("d", "c", c), "grid": "report-grid-cpu"}))
    out = tmp_path / "report"
    result = CliRunner().invoke(
        app, ["grid-report", *map(str, files), "--out", str(out), "--config", "conf/grid-cpu.yaml"]
    )
    assert result.exit_code == 0, result.output
    merged = json.loads((out / "results.json").read_text())
    assert len(merged["cells"]) == 2 and "halfcheetah-medium" in merged["missing"]
    # the config's methods each row lacks, in the config's order
    assert merged["missing_methods"]["hopper-medium"][:3] == ["iql+ot", "iql+oril", "demodice+none"]
    assert "walker2d-medium (iql+ot, iql+oril" in (out / "report.md").read_text()
    # The report ends its runs with the commands that run what is missing, and each runs
    # exactly that: the datasets not run, and each row's methods not run.
    commands = [line for line in (out / "report.md").read_text().splitlines() if line.startswith("otpipe grid ")]
    assert "otpipe grid conf/grid-cpu.yaml --set 'only=[halfcheetah-medium]'" in commands
    whole = {spec.name: [m.name for m in cfg.resolved()] for spec, cfg in load_grid("conf/grid-cpu.yaml").cells()}
    ran = {}
    for command in commands:
        sets = [arg for arg in shlex.split(command)[3:] if arg != "--set"]
        ((spec, cfg),) = load_grid("conf/grid-cpu.yaml", parse_assignments(sets)).cells()
        ran[spec.name] = [m.name for m in cfg.resolved()]
    assert ran == {**{name: whole[name] for name in merged["missing"]}, **merged["missing_methods"]}
    assert len(commands) == len(ran)  # one part a row
    # the config's order (hopper before walker2d), not the order the runs are named in
    assert [c["dataset"] for c in merged["cells"]] == ["hopper-medium", "walker2d-medium"]
    assert "#### Table" in (out / "report.md").read_text() and (out / "scores.png").stat().st_size > 1000
    bad = CliRunner().invoke(app, ["grid-report", str(files[0]), "--out", str(out), "--config", "conf/quickstart.yaml"])
    assert bad.exit_code == 2


def test_grid_report_command_rewrites_the_tables_a_readme_copies_and_nothing_else(tmp_path):
    import json

    from typer.testing import CliRunner

    from otpipe.cli import app

    results = tmp_path / "r.json"
    results.write_text(json.dumps(part("d", "c", cell("hopper-medium-v2", iql_true=ok(60.0, 70.0), iql_ot=ok(80.0)))))
    title = "Table 1, locomotion, 1 expert demo"
    readme = tmp_path / "README.md"
    readme.write_text(f"# Project\n\nBefore.\n\n<!-- report: {title} -->\n| stale |\n<!-- /report -->\n\nAfter.\n")
    out = tmp_path / "report"
    result = CliRunner().invoke(app, ["grid-report", str(results), "--out", str(out), "--readme", str(readme)])
    assert result.exit_code == 0, result.output
    text = readme.read_text()
    assert text.startswith("# Project\n\nBefore.\n\n") and text.endswith("<!-- /report -->\n\nAfter.\n")
    assert "| stale |" not in text and "| hopper-medium | " in text
    assert "IQL+OT total / IQL (true rewards) total: otpipe 1.231" in text  # 80 / 65, the ratio line too
    assert "Source:" not in text

    readme.write_text("<!-- report: Table 9, none such -->\n<!-- /report -->\n")
    bad = CliRunner().invoke(app, ["grid-report", str(results), "--out", str(out), "--readme", str(readme)])
    assert bad.exit_code != 0 and "the report has no table under 'Table 9, none such'" in bad.output
    assert readme.read_text() == "<!-- report: Table 9, none such -->\n<!-- /report -->\n"


def test_the_start_falls_section_counts_final_episodes_that_ended_within_50_steps_on_locomotion_rows():
    def lengths(*seeds):
        return {**ok(1.0), "episode_lengths": {f"seed{i}": list(n) for i, n in enumerate(seeds)}}

    cells = [
        cell("walker2d-medium-expert-v2", iql_ot=lengths([13, 1000], [1000, 50]), iql_true=ok(80.0)),
        cell("hopper-medium-v2", iql_true=lengths([51, 1000])),
        cell("halfcheetah-medium-v2", iql_true=ok(40.0)),  # no lengths: no row
        cell("antmaze-umaze-v2", iql_true=lengths([12, 30])),  # ends at the goal: no row
    ]
    text = start_falls_markdown(cells)
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| dataset")]
    assert text.startswith("#### Do the final episodes fall at the start? Episodes that ended within 50 steps")
    assert "| dataset | iql+ot | iql+true |" in text
    assert rows == ["| walker2d-medium-expert | 2 of 4 | - |", "| hopper-medium | - | 0 of 2 |"]
    assert start_falls_markdown([cell("hopper-medium-v2", iql_true=ok(1.0))]) == ""
    assert text in grid_markdown({"grid": "g", "cells": cells}, load_published(), ["report-table1"])
