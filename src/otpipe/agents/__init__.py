"""Learners: networks, the shared training loops and one module per algorithm."""
