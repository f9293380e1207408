"""A download that is readable HDF5 but fails validation is not kept in the cache."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from otpipe.cli import app
from otpipe.data.d4rl import import_d4rl
from otpipe.data.download import cache_name
from otpipe.data.schema import DatasetError, read_dataset
from otpipe.workspace import downloads_dir
from tests.helpers import d4rl_arrays, write_hdf5

NAME = "hopper_medium-v2.hdf5"


def hdf5_bytes(tmp_path, broken: str | None) -> bytes:
    arrays = d4rl_arrays()
    if broken == "nan":
        arrays["observations"][3, 1] = np.nan
    elif broken == "short":
        arrays["actions"] = arrays["actions"][:-1]
    elif broken == "dims":
        arrays["observations"] = arrays["observations"][:, :5]
        arrays["next_observations"] = arrays["next_observations"][:, :5]
    return write_hdf5(tmp_path / f"{broken}.hdf5", arrays).read_bytes()


@pytest.mark.parametrize("broken", ["nan", "short", "dims"])
def test_a_fixed_server_gets_a_second_chance(server, tmp_path, broken):
    url = server.url(NAME)
    server.files[NAME] = hdf5_bytes(tmp_path, broken)
    with pytest.raises(DatasetError, match="the cached download was deleted") as err:
        import_d4rl(url, tmp_path / "out")
    assert err.value.path == downloads_dir() / cache_name(url)
    assert not (downloads_dir() / cache_name(url)).exists()

    server.files[NAME] = hdf5_bytes(tmp_path, None)  # the server is fixed
    ds = import_d4rl(url, tmp_path / "out")
    assert ds.meta.transitions == 22 and len(server.requests) == 2  # asked again, not served from the cache


def test_the_command_line_says_so_in_one_line_and_exits_2(server, tmp_path):
    url = server.url(NAME)
    server.files[NAME] = hdf5_bytes(tmp_path, "nan")
    runner = CliRunner()
    bad = runner.invoke(app, ["data", "import", "d4rl", url, "--out", str(tmp_path / "out")])
    lines = bad.output.strip().splitlines()
    # off a terminal the download's progress comes as lines; the error is one line after them
    assert bad.exit_code == 2 and lines[-1].startswith("error: ")
    assert all(line.startswith("downloading: ") for line in lines[:-1]), lines
    assert cache_name(url) in bad.output and "NaN" in bad.output
    server.files[NAME] = hdf5_bytes(tmp_path, None)
    ok = runner.invoke(app, ["data", "import", "d4rl", url, "--out", str(tmp_path / "out")])
    assert ok.exit_code == 0, ok.output
    assert read_dataset(tmp_path / "out").meta.transitions == 22
