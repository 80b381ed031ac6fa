"""Data: the Dataset container, its HDF5 store, splits and loaders."""

from assemblykit.data._archives import list_archive_datasets, load_archive, znormalise_series
from assemblykit.data._csv import read_series_csv, write_series_csv
from assemblykit.data._dataset import Dataset
from assemblykit.data._loaders import list_datasets, load
from assemblykit.data._splits import (
    group_splits,
    official_split,
    stratified_splits,
    train_val_test_split,
)
from assemblykit.data._store import DatasetWriter, dataset_digest, load_dataset, save_dataset

__all__ = [
    "Dataset",
    "DatasetWriter",
    "dataset_digest",
    "group_splits",
    "list_archive_datasets",
    "list_datasets",
    "load",
    "load_archive",
    "load_dataset",
    "official_split",
    "read_series_csv",
    "save_dataset",
    "stratified_splits",
    "train_val_test_split",
    "write_series_csv",
    "znormalise_series",
]
