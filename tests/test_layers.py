"""Every import runs downward: the command line -> flows -> tasks -> the library; within the
library, the base and the data layer below labelling and agents.  Only tasks and flows
import Prefect; only `flows.tracking` imports MLflow.

Imports are read from the source (function-local ones too), so a lazy import cannot
hide an upward arrow."""

from __future__ import annotations

from pathlib import Path

import flows
from tasks.caching import CODE_ROOTS, LibraryCode

REPO = Path(__file__).resolve().parents[1]
ROOTS = (*CODE_ROOTS, Path(flows.__file__).resolve().parent)  # src/otpipe, tasks/, flows/

# Lowest first; a module's layer is that of the longest prefix listed.
LAYERS = [
    (
        "base",
        [
            "otpipe",
            "otpipe.io",
            "otpipe.workspace",
            "otpipe.devices",
            "otpipe.params",
            "otpipe.checkpoint",
            "otpipe.envs",
            "otpipe.families",
            "otpipe.antmaze",
            "otpipe.published",
            "otpipe.events",
            "otpipe.progress",
        ],
    ),
    (
        "data and shared pieces",
        # the AntMaze generator writes datasets with the shipped controller (and learnability
        # rolls the generator's collector out): data, not base
        [
            "otpipe.data",
            "otpipe.nn",
            "otpipe.policies",
            "otpipe.evaluation",
            "otpipe.antmaze.generate",
            "otpipe.antmaze.learnability",
        ],
    ),
    ("methods", ["otpipe.labelling", "otpipe.agents"]),
    (
        "configs, records, reports",
        ["otpipe.config", "otpipe.relabel", "otpipe.report", "otpipe.grid_report"],
    ),
    ("Prefect tasks", ["tasks"]),
    ("Prefect flows", ["flows"]),  # flows.tracking, the MLflow glue, among them
    ("command line", ["otpipe.cli"]),
]


def layer_of(module: str) -> int:
    best, found = -1, None
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, found = len(prefix), index
    assert found is not None, f"{module}: in no layer; add it to LAYERS"
    return found


def test_no_module_imports_from_a_layer_above_its_own():
    code = LibraryCode.read(ROOTS)
    upward = []
    for module, imported in code.imports.items():
        for other in imported:
            if layer_of(other) > layer_of(module):
                upward.append(
                    f"{module} ({LAYERS[layer_of(module)][0]}) imports {other} ({LAYERS[layer_of(other)][0]})"
                )
    assert not upward, "\n".join(sorted(upward))


def test_only_tasks_and_flows_import_prefect_and_only_tracking_imports_mlflow():
    import ast

    offenders = []
    for root in ROOTS:
        for file in sorted(root.rglob("*.py")):
            module = ".".join(file.relative_to(root.parent).with_suffix("").parts)
            for node in ast.walk(ast.parse(file.read_text())):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                    if isinstance(node, ast.ImportFrom)
                    else []
                )
                for name in names:
                    top = name.split(".")[0]
                    if top in ("prefect", "prefect_dask") and module.startswith("otpipe"):
                        offenders.append(f"{module} imports {name}")
                    if top == "mlflow" and module != "flows.tracking":
                        offenders.append(f"{module} imports {name}")
    assert not offenders, offenders
