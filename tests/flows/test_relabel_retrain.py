"""relabel with `retrain`: the new version is trained on and recorded like a method run."""

import textwrap
from pathlib import Path

from flows.tracking import Tracker
from otpipe.data.schema import read_dataset
from tests.helpers import write_log

CONFIG = """
name: retrain
dataset: {{path: {dataset}}}
experts: {{top_k: 1}}
methods:
  - {{labeller: "true", learner: iql}}
learners:
  iql: {{hidden: [16, 16], batch_size: 8}}
steps: 20
episodes_per_shard: 2
evaluation: {{episodes: 1}}
relabel: {{settle_s: 0}}
"""


def test_relabel_retrains_on_the_new_version(prefect_harness, make_dataset, isolated_home, tmp_path):
    from flows.relabel import relabel
    from otpipe.config import load_config
    from otpipe.relabel import pipeline_inbox

    config = tmp_path / "retrain.yaml"
    config.write_text(textwrap.dedent(CONFIG.format(dataset=make_dataset(lengths=(5, 8, 3, 6), obs_dim=11, act_dim=3))))
    write_log(tmp_path / "new.parquet", [4, 7], first_id=100, obs_dim=11, act_dim=3, seed=5, env_id="Hopper-v5")
    pipeline_inbox(load_config(config)).push([tmp_path / "new.parquet"])

    out = relabel(str(config), retrain=True)
    assert out["version"] == 2 and out["episodes_added"] == 2
    trained_on = read_dataset(out["version_path"])
    assert trained_on.meta.episodes == 6

    runs = {r.info.run_name: r for r in Tracker().find_runs("otpipe/retrain")}
    seed_run = runs["iql+true/seed0"]
    assert "normalized_score" in seed_run.data.metrics
    assert runs["iql+true"].data.tags["mlflow.parentRunId"] == out["mlflow_run_id"]
    run_dirs = list((isolated_home / "artifacts" / "train_policy").iterdir())
    assert len(run_dirs) == 1 and Path(out["version_path"]).name in (run_dirs[0] / "seed0" / "run.json").read_text()
