"""Prefect events glue: announcing new logs.  The one library module that reaches
Prefect, and only inside its functions, the way `tracking` is the one for MLflow.

`otpipe logs push` and `otpipe logs watch` emit `otpipe.logs.arrived` about the
pipeline's inbox; the trigger of the `relabel/on-new-logs` deployment matches it and
runs the relabel flow with the config file the event names.
"""

from __future__ import annotations

import os
import urllib.error
import urllib.request

from otpipe import workspace

DEFAULT_API_URL = "http://127.0.0.1:4200/api"  # what `make serve` uses without $PREFECT_API_URL
LOGS_ARRIVED = "otpipe.logs.arrived"
INBOX_RESOURCE = "otpipe.inbox."  # + the pipeline's name


def inbox_resource(pipeline: str) -> dict[str, str]:
    return {"prefect.resource.id": f"{INBOX_RESOURCE}{pipeline}", "prefect.resource.name": f"{pipeline} inbox"}


def server_answers(url: str, timeout: float = 2.0) -> bool:
    """Whether a Prefect server answers its health check at the API `url`."""
    try:
        with urllib.request.urlopen(f"{url.rstrip('/')}/health", timeout=timeout) as response:
            return response.status == 200
    except (urllib.error.URLError, OSError):
        return False


def api_url() -> str:
    """`$PREFECT_API_URL`, or where `make serve` starts its server."""
    return os.environ.get("PREFECT_API_URL") or DEFAULT_API_URL


def emit_logs_arrived(pipeline: str, config: str, files: list[str]) -> str:
    """Announce `files` in `pipeline`'s inbox; returns what happened, in words.

    Only to a server that answers: otherwise Prefect would start a temporary one of
    its own, on which no deployment listens.  The files then wait for the next
    scheduled run.
    """
    url = api_url()
    if not server_answers(url):
        return f"not announced: no Prefect server answers at {url} (the files wait for the next scheduled relabel run)"
    os.environ["PREFECT_API_URL"] = url  # before Prefect reads its settings
    workspace.prefect_defaults()
    from prefect.events import emit_event
    from prefect.events.worker import EventsWorker

    event = emit_event(
        event=LOGS_ARRIVED,
        resource=inbox_resource(pipeline),
        payload={"pipeline": pipeline, "config": config, "files": files},
    )
    EventsWorker.drain_all(timeout=30)  # sent by a background worker: wait before the process exits
    if event is None:
        return "not announced: Prefect did not emit the event (see its log)"
    return f"announced {LOGS_ARRIVED} (event {event.id}) to {url}"
