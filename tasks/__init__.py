"""Prefect tasks: thin adapters from (paths, configs) to otpipe calls, cached by content.

Importing this package sets Prefect's defaults for otpipe before Prefect reads its
settings (`otpipe.workspace.prefect_defaults`); values already in the environment win.
"""

from otpipe import workspace

workspace.prefect_defaults()
