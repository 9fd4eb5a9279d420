"""gcl.datasets: demo sources → LeRobot v3.0 datasets, and loading them back (docs/design.md §1).

Names load on first use (PEP 562), so importing :mod:`gcl.datasets.options` stays light.
"""

from __future__ import annotations

from gcl.lazy import lazy_names

_WHERE = {
    "DatasetSpec": "gcl.datasets.writer",
    "DemoDataset": "gcl.datasets.reader",
    "Episode": "gcl.datasets.schema",
    "IngestSettings": "gcl.datasets.options",
    "SourceData": "gcl.datasets.sources.base",
    "detect_format": "gcl.datasets.ingestion",
    "ingest": "gcl.datasets.ingestion",
    "load_dataset": "gcl.datasets.reader",
    "write_dataset": "gcl.datasets.writer",
}

__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
