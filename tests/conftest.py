"""Shared fixtures: tiny datasets made on the spot, an isolated workspace."""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import sqlite3
import tempfile

# Before anything imports `flows` (which points Prefect's results at $OTPIPE_HOME):
# the whole session writes under a temporary workspace, never the developer's.
_SESSION_HOME = tempfile.mkdtemp(prefix="otpipe-tests-")
atexit.register(shutil.rmtree, _SESSION_HOME, ignore_errors=True)  # a run leaves no workspace behind
os.environ["OTPIPE_HOME"] = _SESSION_HOME
os.environ["PREFECT_HOME"] = os.path.join(_SESSION_HOME, "prefect")
os.environ["PREFECT_LOCAL_STORAGE_PATH"] = os.path.join(_SESSION_HOME, "prefect", "results")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
os.environ.pop("MLFLOW_TRACKING_URI", None)
os.makedirs(os.environ["PREFECT_HOME"], exist_ok=True)
# Many tests compile the same tiny programs (a flow test's trainings and rollouts, again in
# every flow test, and in the processes they start): XLA's persistent cache, for this
# session only, compiles each once.  A cached program is the compiled one, bit for bit.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(_SESSION_HOME, "jax-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
# Compiling is most of the suite's time (test_ot.py and test_fast_sinkhorn.py: 170 CPU-s
# from an empty cache, 33 s from a full one) and the tests' arrays are tiny, so LLVM
# optimises less: level 1 instead of 3 compiles those two files in 139 CPU-s.  The
# programs compute the same thing; sums may round differently, which the float
# tolerances allow (at level 0 DemoDICE's stacked seeds drift from the seed trained
# alone beyond them: tests/agents/test_stack.py).  A test that starts a process hands
# it these flags (tests.helpers.with_xla_flags), so both sides of a comparison compile alike.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=1"
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

import threading

import pytest

from otpipe.data.schema import DatasetMeta, make_table, write_dataset
from tests.helpers import RangeServer, random_transitions  # helpers also registers the Toy-v0 env


@pytest.fixture(scope="session")
def empty_mlflow_store(tmp_path_factory):
    """An MLflow store with its tables made and nothing recorded, made once a worker.

    MLflow makes a new SQLite store's tables by running its schema migrations, 5-7 s
    here, and every test that records starts from a store of its own: a copy of this one
    is the same empty store in milliseconds."""
    from flows.tracking import Tracker

    db = tmp_path_factory.mktemp("mlflow-store") / "mlflow.db"
    Tracker(f"sqlite:///{db}")
    return db


@pytest.fixture(autouse=True)
def isolated_home(tmp_path_factory, monkeypatch, empty_mlflow_store):
    """Each test gets its own OTPIPE_HOME so caches never leak between tests, with an
    empty MLflow store in it (where Tracker would make one).  Beside the test's tmp_path,
    not in it: tests that check their tmp_path for leftovers find it empty."""
    home = tmp_path_factory.mktemp("otpipe-home")
    monkeypatch.setenv("OTPIPE_HOME", str(home))
    db = home / "mlflow.db"
    shutil.copyfile(empty_mlflow_store, db)
    with contextlib.closing(sqlite3.connect(db)) as store, store:
        # MLflow's "Default" experiment keeps the artifact root it was made with: this home's.
        store.execute(
            "UPDATE experiments SET artifact_location = ? WHERE name = 'Default'",
            (f"{(home / 'mlflow-artifacts').as_uri()}/0",),
        )
    # MLflow's process-wide tracking URI (mlflow.set_tracking_uri sets it) must not carry a
    # test's store into the next test.
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    return home


@pytest.fixture
def make_dataset(tmp_path):
    """Write a small random dataset; returns its path."""

    def _make(lengths=(5, 8, 3), obs_dim=3, act_dim=2, seed=0, rewards=True, name="tiny", env_id="Hopper-v5", **kw):
        cols = random_transitions(lengths, obs_dim, act_dim, seed, rewards)
        table = make_table(**cols)
        meta = DatasetMeta(name, env_id, obs_dim, act_dim, ref_min_score=0.0, ref_max_score=100.0)
        path = tmp_path / f"{name}-{seed}"
        write_dataset(path, table, meta, **kw)
        return path

    return _make


@pytest.fixture(scope="session")
def prefect_harness():
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=180):
        yield


@pytest.fixture
def server(monkeypatch):
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    srv = RangeServer()  # a local HTTP server for the download tests
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


# Fixtures that start Prefect servers, and modules that start processes or roll policies
# out for long: `make test-fast` (-m "not slow") skips them; `make test` runs everything.
SLOW_FIXTURES = {"prefect_harness", "prefect_server"}
SLOW_MODULES = {
    "test_sharding.py",
    "test_cli_pipeline.py",
    "test_runners.py",
    "test_policies.py",
    "test_generate.py",
    "test_train.py",
    "test_label.py",
    "test_stack.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SLOW_FIXTURES & set(getattr(item, "fixturenames", ())) or item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
