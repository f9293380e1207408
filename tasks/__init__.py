"""Prefect tasks: thin adapters from (paths, configs) to otpipe calls, cached by content.

Importing this package sets Prefect's defaults for otpipe (before Prefect reads its
settings): its home and persisted results under `$OTPIPE_HOME`, no analytics (these
machines have no internet), and a patient start-up for the temporary server on a
busy 2-core machine.  Values already in the environment win.
"""

import os

from otpipe import workspace

_home = workspace.home()
os.environ.setdefault("PREFECT_HOME", str(_home / "prefect"))
os.environ.setdefault("PREFECT_LOCAL_STORAGE_PATH", str(_home / "prefect" / "results"))
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
os.makedirs(os.environ["PREFECT_HOME"], exist_ok=True)
