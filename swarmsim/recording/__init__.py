"""rerun recordings of swarmsim runs: the factory, the moving swarm, stocks and events.

``record_run`` records one replicate from arrays and frames (what ``swarmsim run --rerun``
uses); ``record_directory`` records from a results directory (``swarmsim rerun``).
"""

from swarmsim.recording.directory import record_directory
from swarmsim.recording.inputs import RecordingError
from swarmsim.recording.record import record_run

__all__ = ["RecordingError", "record_directory", "record_run"]
