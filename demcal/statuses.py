"""The status sets, one StrEnum each, shared by the core, the storage, the service, the worker and the CLI (the
page reads them from the API's /parameters)."""

from __future__ import annotations

from enum import StrEnum


class JobStatus(StrEnum):
    """Of a calibration, sensitivity or noise-floor job."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


FINISHED_JOB_STATUSES = frozenset({JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED})


class EvaluationStatus(StrEnum):
    """Of one objective evaluation, and of each test within it."""

    SUCCEEDED = "succeeded"
    FAILED = "failed"
    """A simulation failed: the optimizer is told a penalty value."""
    STOPPED_EARLY = "stopped_early"
    """The simulations were stopped once the value was known to be no better than the bound it is told."""
