"""The CPU grid's queue copies each finished part's results out, skips the parts it has,
leaves out those the published parts' jsons hold, goes on past a failed part and ends
non-zero naming it.

The grid itself is not under test here (the flow tests run it): a stand-in `otpipe` in the
worktree's .venv records its arguments, writes a results.json as the grid does, and fails
for one dataset.
"""

import json
import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "grid_cpu_parts.sh"

STAND_IN = """#!/usr/bin/env bash
echo "$*" >> "$OTPIPE_HOME/calls.log"
case "$*" in *only=\\[halfcheetah-medium-expert\\]*methods=\\[iql+oril*) exit 3 ;; esac
run="$OTPIPE_HOME/reports/report-grid-cpu/run-$(date +%s%N)"
mkdir -p "$run" && printf '{"args": "%s"}' "$*" > "$run/results.json"
"""


def _queue(tmp_path: Path) -> subprocess.CompletedProcess:
    bin_dir = tmp_path / "worktree" / ".venv" / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    (bin_dir / "otpipe").write_text(STAND_IN)
    (bin_dir / "otpipe").chmod(0o755)
    env = {
        "PATH": os.environ["PATH"],
        "GRID_WORKTREE": str(tmp_path / "worktree"),
        "OTPIPE_HOME": str(tmp_path / "home"),
        "PARTS_DIR": str(tmp_path / "parts"),
        "PUBLISHED_DIR": str(tmp_path / "published"),
    }
    return subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True, check=False)


def _publish(tmp_path: Path, name: str, dataset: str, methods: list[str]) -> None:
    folder = tmp_path / "published"
    folder.mkdir(exist_ok=True)
    cell = {"dataset": dataset, "methods": {method: {"scores": [1.0, 2.0]} for method in methods}}
    (folder / name).write_text(json.dumps({"cells": [cell]}))


def test_the_queue_keeps_finished_parts_and_names_a_failed_one(tmp_path):
    _publish(tmp_path, "part-1.json", "walker2d-medium-expert", ["iql+true", "iql+ot", "bc+none"])
    _publish(tmp_path, "part-2.json", "walker2d-medium-expert", ["demodice+none"])
    _publish(tmp_path, "part-3.json", "walker2d-medium-expert", ["td3bc+true"])  # half of a2
    _publish(tmp_path, "part-4.json", "hopper-medium-expert", ["iql+oril", "td3bc+ot@centred"])

    first = _queue(tmp_path)
    assert first.returncode == 1
    assert "FAILED: halfcheetah-medium-expert-b2 (run the script again" in first.stdout
    parts = sorted(p.name for p in (tmp_path / "parts").iterdir())
    assert len(parts) == 8 and "halfcheetah-medium-expert-b2.json" not in parts
    assert not {"walker2d-medium-expert-a1.json", "walker2d-medium-expert-c.json"} & set(parts)  # published
    b1 = json.loads((tmp_path / "parts" / "walker2d-medium-expert-b1.json").read_text())
    assert "only=[walker2d-medium-expert]" in b1["args"]
    assert "only_methods=[iql+ot@10demos, iql+ot@10demos-a1b1]" in b1["args"]  # its own part's json
    bc = json.loads((tmp_path / "parts" / "walker2d-medium-expert-d.json").read_text())
    assert "only_methods=[bc10+none@all, bc10+none]" in bc["args"]  # walker2d-medium-expert's alone
    assert "halfcheetah-medium-expert-d.json" not in parts

    (tmp_path / "home" / "calls.log").unlink()
    second = _queue(tmp_path)  # resumes: only the failed part runs again
    assert second.returncode == 1
    calls = (tmp_path / "home" / "calls.log").read_text().splitlines()
    assert len(calls) == 1 and "only_methods=[iql+oril, td3bc+ot@centred]" in calls[0]
    assert second.stdout.count(" skip ") == 10
    assert all(f"skip walker2d-medium-expert-{p} (published)" in second.stdout for p in ("a1", "c"))


def test_a_published_json_it_cannot_read_stops_every_part_from_running(tmp_path):
    _publish(tmp_path, "part-1.json", "walker2d-medium-expert", ["iql+true", "iql+ot"])
    (tmp_path / "published" / "part-2.json").write_text('{"cells": [{"dataset": "walker2d-me')

    queue = _queue(tmp_path)
    assert queue.returncode == 1
    assert "part-2.json: not a grid part's results.json" in queue.stderr
    assert queue.stdout.count("cannot tell whether") == 11  # a1's too, though part-1 holds it
    assert not (tmp_path / "home" / "calls.log").exists()
