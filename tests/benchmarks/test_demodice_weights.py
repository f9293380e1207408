"""The DemoDICE weights benchmark reads a trained run's own D and nu at its last checkpoint."""

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from benchmarks import demodice_weights
from otpipe.cli import app
from otpipe.data.schema import read_dataset
from tests.agents.test_demodice import datasets  # noqa: F401 (the fixture)

TINY = ["--param", "hidden=[32, 32]", "--param", "batch_size=32"]
RATES = ["--param", "actor_lr=0.001", "--param", "nu_lr=0.001", "--param", "disc_lr=0.001"]


def test_the_demos_share_of_the_weight_is_printed_and_another_learners_run_refused(tmp_path, datasets, capsys):  # noqa: F811
    unlabeled, experts = datasets
    run = tmp_path / "run"
    args = ["train", str(unlabeled.path), "--out", str(run), "--algo", "demodice", "--steps", "300"]
    result = CliRunner().invoke(app, [*args, "--log-every", "100", *TINY, *RATES, "--experts", str(experts.path)])
    assert result.exit_code == 0, result.output
    demodice_weights.main([str(run)])
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith(
        "DemoDICE weights over the union's 80 rows (16 of them the demos', 20.00%; 0 of the data's copy them)"
    )
    share = (
        r"effective sample 0\.\d{4} of the union, the heaviest 1% of rows carry \d+\.\d\d%; the demos' rows ([\d.]+)%"
    )
    fitted, union = (
        re.match(rf"  {how}: {share} \(([\d.]+) times their share\), with their copies ([\d.]+)%", line)
        for how, line in (("as the actor fits them, per batch", out[1]), ("one weight over the union", out[2]))
    )
    # the fixture's expert acts unlike the data at the same states: DemoDICE weighs its rows up
    assert float(union.group(2)) > 1.5
    # normalised per batch of 32 the demos' rows still count for more than their share, and no
    # more than over the union (no row outweighs the rest of its batches more than of the union)
    assert 20.0 < float(fitted.group(1)) <= float(union.group(1)) + 1e-9
    assert fitted.group(1) == fitted.group(3)  # no copies: the demos are not the data's episodes
    assert re.fullmatch(r"  a batch of 32: median effective sample 0\.\d{3} of it", out[3])
    assert out[4].startswith("  discriminator logits (means): demos ")
    demodice_weights.main([str(run), "--resample", str(tmp_path / "fit"), "--without-demos", "--rows", "200"])
    fit = read_dataset(tmp_path / "fit")
    assert (fit.meta.episodes, fit.meta.transitions, fit.meta.env_id) == (200, 200, "Hopper-v5")
    assert fit.meta.source["without_demos"] and not fit.labelled  # the fixture has no rewards to carry
    demo_pairs = {np.r_[o, a].tobytes() for o, a in zip(experts.column("observation"), experts.column("action"))}
    drawn = [np.r_[o, a].tobytes() for o, a in zip(fit.column("observation"), fit.column("action"))]
    assert not demo_pairs & set(drawn) and len(set(drawn)) > 20  # the data's rows only, many of them
    with pytest.raises(SystemExit):
        demodice_weights.main([str(run), str(run), "--resample", str(tmp_path / "two")])
    all_demos = {"shares": np.full(3, 1 / 3), "demo_rows": np.ones(3, bool)}
    with pytest.raises(SystemExit, match="nothing to draw without them"):
        demodice_weights.resample(run, all_demos, tmp_path / "none", None, True, 0)
    assert not (tmp_path / "none").exists()
    (tmp_path / "iql").mkdir()
    (tmp_path / "iql" / "run.json").write_text(json.dumps({"algo": "iql"}))
    with pytest.raises(SystemExit, match="'iql' run, not DemoDICE's"):
        demodice_weights.main([str(tmp_path / "iql")])
