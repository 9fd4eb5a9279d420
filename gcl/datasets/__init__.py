"""gcl.datasets: demo sources → LeRobot v3.0 datasets, and loading them back (docs/design.md §1).

Names load on first use (PEP 562), so importing :mod:`gcl.datasets.options` stays light.
"""

from __future__ import annotations

from gcl.lazy import lazy_names

_WHERE = {
    "DemoDataset": "gcl.datasets.lerobot_io",
    "Episode": "gcl.datasets.lerobot_io",
    "IngestSettings": "gcl.datasets.options",
    "SourceData": "gcl.datasets.sources.base",
    "detect_format": "gcl.datasets.ingestion",
    "ingest": "gcl.datasets.ingestion",
    "load_dataset": "gcl.datasets.lerobot_io",
    "write_dataset": "gcl.datasets.lerobot_io",
}

__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
