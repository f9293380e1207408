"""The DemoDICE weights benchmark reads a trained run's own D and nu at its last checkpoint."""

import json
import re

import pytest
from typer.testing import CliRunner

from benchmarks import demodice_weights
from otpipe.cli import app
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
    assert out[0].endswith("DemoDICE weights over the union's 80 rows (16 of them the demos', 20.00%)")
    assert re.fullmatch(r"  effective sample 0\.\d{4} of the union, the heaviest 1% of rows carry \d+\.\d\d%", out[1])
    # the fixture's expert acts unlike the data at the same states: DemoDICE weighs its rows up
    times = float(re.search(r"the demos' rows carry .* of the weight, ([\d.]+) times their share", out[2]).group(1))
    assert times > 1.5
    assert out[3].startswith("  discriminator logits (means): demos ")
    (tmp_path / "iql").mkdir()
    (tmp_path / "iql" / "run.json").write_text(json.dumps({"algo": "iql"}))
    with pytest.raises(SystemExit, match="'iql' run, not DemoDICE's"):
        demodice_weights.main([str(tmp_path / "iql")])
