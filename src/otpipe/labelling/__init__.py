"""Reward labellers: one module per labeller; the OT solver pieces beside them.

OT labelling reads atoms -> cost (`costs`) -> solver (`sinkhorn`) -> per-step cost ->
squashing (`ot`), each replaceable on its own.
"""

from otpipe.labelling.costs import COSTS, cosine, euclidean, get_cost, sqeuclidean
from otpipe.labelling.ot import (
    ATOM_KINDS,
    SQUASHINGS,
    OTConfig,
    OTConvergenceWarning,
    OTResult,
    atoms,
    label_dataset_ot,
    ot_label,
    ot_label_dataset,
    ot_rewards,
)
from otpipe.labelling.sinkhorn import Sinkhorn, SinkhornOutput

__all__ = [
    "ATOM_KINDS",
    "COSTS",
    "SQUASHINGS",
    "OTConfig",
    "OTConvergenceWarning",
    "OTResult",
    "Sinkhorn",
    "SinkhornOutput",
    "atoms",
    "cosine",
    "euclidean",
    "get_cost",
    "label_dataset_ot",
    "ot_label",
    "ot_label_dataset",
    "ot_rewards",
    "sqeuclidean",
]
