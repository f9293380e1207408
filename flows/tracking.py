"""MLflow glue for the flows: the only module that imports mlflow (the library never does).

Everything goes through `MlflowClient` with explicit run ids, because MLflow's
active run is thread-local and Prefect runs tasks in worker threads.  With the
default store (SQLite under `$OTPIPE_HOME`) artifacts go under `$OTPIPE_HOME` too,
never to `./mlruns` in whatever the working directory is.  Every run is tagged with
the otpipe version and, in a git checkout, its commit.
"""

from __future__ import annotations

import functools
import json
import os
import socket
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from otpipe import workspace

PARENT_TAG = "mlflow.parentRunId"
HOST_TAG, PID_TAG = "otpipe.host", "otpipe.pid"
MAX_BATCH = 1000  # MLflow's log_batch limit on metrics per call


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{workspace.home() / 'mlflow.db'}"


def ui_url() -> str:
    """Where the MLflow UI is (`make ui`), for links from Prefect and the command line."""
    return os.environ.get("OTPIPE_MLFLOW_UI", "http://127.0.0.1:5000").rstrip("/")


@functools.cache
def code_tags() -> dict[str, str]:
    """The otpipe version, and the git commit (with `-dirty` for uncommitted changes) when
    otpipe runs from a checkout."""
    import subprocess

    import otpipe

    tags = {"otpipe.version": otpipe.__version__}
    root = Path(__file__).resolve().parents[1]  # flows/ is at the top of the checkout
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if commit.returncode == 0:
            dirty = subprocess.run(
                ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                timeout=10,
            )
            tags["mlflow.source.git.commit"] = commit.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return tags


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested config -> `{"a.b": "value"}`, values as MLflow's 500-char strings."""
    out: dict[str, str] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, f"{name}."))
        else:
            text = value if isinstance(value, str) else json.dumps(value, default=str)
            out[name] = text[:500]
    return out


# An MLflow "model from code": MLflow runs this file to load the model (no pickle of
# ours, nor of the user's, is ever written or read).  It maps a batch of observations
# to the policy's deterministic actions, with otpipe installed and nothing else of it.
POLICY_MODEL_CODE = """\
import numpy as np
from mlflow.models import set_model
from mlflow.pyfunc import PythonModel


class OtpipePolicy(PythonModel):
    def load_context(self, context):
        from otpipe.agents.train import load_policy

        self.policy = load_policy(context.artifacts["policy"])

    def predict(self, context, model_input, params=None):
        observations = np.asarray(model_input, np.float32)
        return np.asarray(self.policy.mean_action(np.atleast_2d(observations)), np.float32)


set_model(OtpipePolicy())
"""


class Tracker:
    def __init__(self, uri: str | None = None):
        from mlflow.tracking import MlflowClient

        self.uri = uri or tracking_uri()
        if self.uri.startswith("sqlite:///"):
            db = Path(self.uri.removeprefix("sqlite:///"))
            db.parent.mkdir(parents=True, exist_ok=True)
            if not db.exists():
                # MLflow makes the store's "Default" experiment when it creates the tables,
                # with its artifacts in ./mlruns of whatever the working directory is: make
                # the store here, its artifact root beside it.
                from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

                SqlAlchemyStore(self.uri, (db.parent / "mlflow-artifacts").as_uri())
        self.client = MlflowClient(tracking_uri=self.uri)

    def experiment_id(self, name: str) -> str:
        exp = self.client.get_experiment_by_name(name)
        if exp:
            return exp.experiment_id
        location = None
        if self.uri.startswith("sqlite:///"):  # a local store: its artifacts beside it, not in ./mlruns
            store_dir = Path(self.uri.removeprefix("sqlite:///")).parent
            location = (store_dir / "mlflow-artifacts" / name.replace("/", "-")).as_uri()
        return self.client.create_experiment(name, artifact_location=location)

    def start_run(
        self,
        experiment: str,
        run_name: str,
        params: Mapping | None = None,
        tags: Mapping | None = None,
        parent_run_id: str | None = None,
    ) -> str:
        # Who runs it, so that a later process can tell a run whose process died (`end_dead_runs`).
        owner = {HOST_TAG: socket.gethostname(), PID_TAG: str(os.getpid())}
        all_tags = {**code_tags(), **owner, **{k: str(v) for k, v in (tags or {}).items()}}
        if parent_run_id:
            all_tags[PARENT_TAG] = parent_run_id
        run = self.client.create_run(self.experiment_id(experiment), run_name=run_name, tags=all_tags)
        if params:
            self.log_params(run.info.run_id, params)
        return run.info.run_id

    def log_params(self, run_id: str, params: Mapping) -> None:
        from mlflow.entities import Param

        items = [Param(k, v) for k, v in flatten(params).items()]
        for i in range(0, len(items), 100):
            self.client.log_batch(run_id, params=items[i : i + 100])

    def log_metrics(self, run_id: str, metrics: Mapping[str, float], step: int = 0) -> None:
        self.log_history(run_id, [{"step": step, **metrics}])

    def log_history(self, run_id: str, history: Iterable[Mapping[str, Any]]) -> None:
        """Rows of `{"step": n, name: value, ...}` as batched metric logs."""
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics = [
            Metric(k, float(v), now, int(row.get("step", 0)))
            for row in history
            for k, v in row.items()
            if k != "step" and isinstance(v, (int, float)) and not isinstance(v, bool)
        ]
        for i in range(0, len(metrics), MAX_BATCH):
            self.client.log_batch(run_id, metrics=metrics[i : i + MAX_BATCH])

    def set_tags(self, run_id: str, tags: Mapping[str, Any]) -> None:
        for k, v in tags.items():
            self.client.set_tag(run_id, k, str(v))

    def log_artifact(self, run_id: str, path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(run_id, str(path), artifact_path)

    def end_run(self, run_id: str, status: str = "FINISHED") -> None:
        self.client.set_terminated(run_id, status)

    def log_dataset(
        self, run_id: str, name: str, path: str | Path, digest: str, context: str, profile: Mapping | None = None
    ) -> None:
        """A dataset folder as an MLflow input of the run (`mlflow.log_input`'s record)."""
        from mlflow.entities import Dataset, DatasetInput, InputTag

        dataset = Dataset(
            name=name,
            digest=digest[:36],
            source_type="local",
            source=json.dumps({"uri": Path(path).resolve().as_uri()}),
            profile=json.dumps(dict(profile or {})),
        )
        self.client.log_inputs(run_id, [DatasetInput(dataset, tags=[InputTag("mlflow.data.context", context)])])

    def log_policy_model(
        self, run_id: str, policy_file: str | Path, obs_dim: int, act_dim: int, name: str = "policy"
    ) -> None:
        """The trained policy as an MLflow pyfunc model of the run: `mlflow.pyfunc.load_model`
        gives a model whose `predict` maps observations `(N, obs_dim)` to actions `(N, act_dim)`."""
        import tempfile
        import warnings

        import mlflow
        import numpy as np
        from mlflow.models import ModelSignature
        from mlflow.types import Schema, TensorSpec

        import otpipe

        signature = ModelSignature(
            inputs=Schema([TensorSpec(np.dtype(np.float32), (-1, obs_dim))]),  # unnamed: predict takes the array itself
            outputs=Schema([TensorSpec(np.dtype(np.float32), (-1, act_dim))]),
        )
        # Saved to a folder and logged as the run's artifacts, not `mlflow.pyfunc.log_model`:
        # that one needs MLflow's process-wide tracking URI and active run, which threads and
        # other workspaces in the same process would see.
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            # The signature is given: MLflow's hints about type hints and examples are noise in a flow's log.
            warnings.simplefilter("ignore", UserWarning)
            code = Path(tmp) / "otpipe_policy_model.py"
            code.write_text(POLICY_MODEL_CODE)
            model_dir = Path(tmp) / name
            mlflow.pyfunc.save_model(
                str(model_dir),
                python_model=str(code),
                artifacts={"policy": str(policy_file)},
                signature=signature,
                pip_requirements=[f"otpipe=={otpipe.__version__}"],
            )
            self.client.log_artifacts(run_id, str(model_dir), name)

    def run_url(self, run_id: str) -> str:
        run = self.client.get_run(run_id)
        return f"{ui_url()}/#/experiments/{run.info.experiment_id}/runs/{run_id}"

    def end_dead_runs(self) -> list[str]:
        """Mark KILLED the RUNNING runs whose process, on this host, is gone (a SIGKILLed flow)."""
        import psutil

        host, ended = socket.gethostname(), []
        experiments = [e.experiment_id for e in self.client.search_experiments()]
        if not experiments:
            return ended
        for run in self.client.search_runs(
            experiments, filter_string=f"attributes.status = 'RUNNING' and tags.`{HOST_TAG}` = '{host}'"
        ):
            pid = int(run.data.tags.get(PID_TAG, "0") or 0)
            if pid and not psutil.pid_exists(pid):
                self.client.set_terminated(run.info.run_id, "KILLED")
                ended.append(run.info.run_id)
        return ended

    def find_runs(self, experiment: str, filter_string: str = "") -> list:
        exp = self.client.get_experiment_by_name(experiment)
        if exp is None:
            return []
        return self.client.search_runs([exp.experiment_id], filter_string=filter_string)
