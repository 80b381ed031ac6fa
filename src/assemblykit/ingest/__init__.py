"""Sensor formats: readers that turn real logs and streams into Datasets."""

from assemblykit.ingest.dynpick import (
    DynPickCalibration,
    DynPickRecording,
    read_dynpick,
    read_serial,
    to_dataset,
)

__all__ = ["DynPickCalibration", "DynPickRecording", "read_dynpick", "read_serial", "to_dataset"]
