"""Float64 references and test clouds shared by the labelling tests."""

import numpy as np
from scipy.special import logsumexp

D = 5  # atom dimension of most tests: one dimension keeps the number of jit compilations small
EPS = 0.01


def walk(T, d=D, seed=0, scale=0.1, offset=None):
    """A trajectory-like cloud: a random walk around a random (or given) point."""
    rng = np.random.default_rng(seed)
    start = rng.normal(size=d) if offset is None else np.asarray(offset, np.float64)
    return (np.cumsum(rng.normal(size=(T, d)), 0) * scale + start).astype(np.float32)


def gaussian(T, d=D, seed=0):
    """An unstructured cloud: far slower for Sinkhorn at epsilon 0.01 than a trajectory."""
    return np.random.default_rng(seed).normal(size=(T, d)).astype(np.float32)


# --------------------------------------------------------------- float64 reference


def reference_cost(x, y, cost):
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if cost == "cosine":
        norms = np.linalg.norm(x, axis=1)[:, None] * np.linalg.norm(y, axis=1)[None, :]
        return 1.0 - x @ y.T / (norms + 1e-8)
    sq = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
    return sq if cost == "sqeuclidean" else np.sqrt(sq)


def reference_plan(C, eps=EPS, tol=1e-12, iterations=None):
    """Float64 log-domain Sinkhorn from f = g = 0 (g first, then f), to `tol` or a fixed count."""
    C = np.asarray(C, np.float64)
    n, m = C.shape
    f, g = np.zeros(n), np.zeros(m)
    for it in range(iterations or 100_000):
        g = -eps * np.log(m) - eps * logsumexp((f[:, None] - C) / eps, axis=0)
        f = -eps * np.log(n) - eps * logsumexp((g[None, :] - C) / eps, axis=1)
        if iterations is None and it % 10 == 9:
            col = np.exp(logsumexp((f[:, None] + g[None, :] - C) / eps, axis=0))
            if np.abs(col - 1 / m).sum() < tol:
                break
    else:
        assert iterations is not None, "the float64 reference did not converge"
    return np.exp((f[:, None] + g[None, :] - C) / eps)
