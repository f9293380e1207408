import sys
import textwrap

import pytest

from flows import serve
from tests.helpers import TINY_DATASET, TINY_PIPELINE, clean_env, free_port, start, stop, wait_for

SERVER_START_S = 240  # `prefect server start` takes 10-90 s on the busy 2-core machine


@pytest.fixture
def tiny_config(tmp_path):
    def write(name="tiny"):
        path = tmp_path / f"{name}.yaml"
        path.write_text(textwrap.dedent(TINY_PIPELINE.format(name=name, dataset=TINY_DATASET)))
        return path

    return write


@pytest.fixture(scope="module")
def prefect_server(tmp_path_factory):
    """A real `prefect server start` on a free port, with its own PREFECT_HOME."""
    root = tmp_path_factory.mktemp("prefect-server")
    port = free_port()
    url = f"http://127.0.0.1:{port}/api"
    log = root / "server.log"
    env = clean_env(PREFECT_HOME=str(root / "home"), PREFECT_API_URL=url)
    process = start(
        [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port)], env, log
    )
    try:
        wait_for(lambda: serve.server_answers(url), SERVER_START_S, process, log, "prefect server")
        yield url
    finally:
        stop(process)
