"""What a killed flow leaves behind, cleaned by the next one.

A flow run without a Prefect server of its own starts a temporary one (a uvicorn
subprocess); killed with SIGKILL, the flow cannot stop it, and the orphan keeps its
port and its SQLite database for ever.  Its MLflow runs stay RUNNING.  Entry points
call `clean_leftovers()` first: temporary servers of this Prefect home whose flow
process is gone are stopped, and MLflow runs of dead processes on this host are
marked KILLED (`flows.tracking.Tracker.end_dead_runs`).  Every flow does this when
it starts (`clean_leftovers`).
"""

from __future__ import annotations

import os

EPHEMERAL_APP = "prefect.server.api.server:create_app"


def orphaned_servers(prefect_home: str | None = None) -> list:
    """Temporary Prefect servers of `prefect_home` (default: this process's) whose parent died."""
    import psutil

    home = os.path.realpath(prefect_home or os.environ.get("PREFECT_HOME", os.path.expanduser("~/.prefect")))
    found = []
    for process in psutil.process_iter(["pid", "ppid", "cmdline", "uids"]):
        try:
            if EPHEMERAL_APP not in (process.info["cmdline"] or []) or process.info["uids"].real != os.getuid():
                continue
            env = process.environ()
            if env.get("PREFECT__SERVER_EPHEMERAL") != "1" or os.path.realpath(env.get("PREFECT_HOME", "")) != home:
                continue
            parent = psutil.Process(process.info["ppid"]) if process.info["ppid"] > 1 else None
            if parent is None or parent.status() == psutil.STATUS_ZOMBIE:
                found.append(process)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


def stop_orphaned_servers(prefect_home: str | None = None) -> int:
    import psutil

    servers = orphaned_servers(prefect_home)
    for server in servers:
        server.terminate()
    _, alive = psutil.wait_procs(servers, timeout=10)
    for server in alive:
        server.kill()
    return len(servers)


def clean_leftovers(tracker) -> None:
    """Stop this Prefect home's orphaned temporary servers; end dead processes' MLflow runs."""
    stop_orphaned_servers()
    tracker.end_dead_runs()
