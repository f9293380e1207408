"""The Prefect tasks: cached adapters from (paths, typed configs) to otpipe's step functions.

Each cached task (`caching.cached_step`) writes its output folder `out`, named by
its cache key, and returns it; `task.fn(**inputs)` runs the step without Prefect.
A folder that is already there was completed by a run that died before Prefect
stored its record, so it is returned as it is (folders appear whole, by rename);
training is the exception: its folder fills while it trains, and an unfinished
one continues from its checkpoints.

A task's key follows its code: the import closure of the task's own module (this
package's and the `otpipe` modules it reaches), so a module holds the tasks that
run the same library code.

- `datasets`: the generated or user dataset; `experts`: the expert demos;
- `labels`: one task per shard, then the merge; `training`: train every seed, evaluate;
- `logs`: new log files staged for the relabel flow;
- `caching`: the cache policy; `progress`: long steps' progress in the Prefect log.

Importing it has no side effects (a Dask worker imports it from the installed package).
"""
