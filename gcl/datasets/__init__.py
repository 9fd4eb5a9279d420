"""gcl.datasets: demo sources → LeRobot v3.0 datasets, and loading them back (DESIGN.md §1)."""

from gcl.datasets.ingest import detect_format, ingest
from gcl.datasets.lerobot_io import DemoDataset, Episode, load_dataset, write_dataset
from gcl.datasets.options import IngestOptions
from gcl.datasets.sources.generate import open_generate


def generate(task: str, episodes: int, output, seed: int = 0, keep_failures: bool = False, **options) -> dict:
    """Write ``episodes`` expert demonstrations of ``task`` at ``output`` (the ``--generate`` path of ingest)."""
    return ingest(None, output, IngestOptions(generate=task, episodes=episodes, seed=seed,
                                              keep_failures=keep_failures, **options))


__all__ = [
    "DemoDataset", "Episode", "IngestOptions", "detect_format", "generate", "ingest", "load_dataset",
    "open_generate", "write_dataset",
]
