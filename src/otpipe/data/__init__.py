"""Datasets: the on-disk contract, the sources that feed it, and expert selection."""

from otpipe.data.schema import Dataset, DatasetError, DatasetMeta, read_dataset, write_dataset

__all__ = ["Dataset", "DatasetError", "DatasetMeta", "read_dataset", "write_dataset"]
