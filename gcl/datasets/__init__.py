"""gcl.datasets: demo sources → LeRobot v3.0 datasets, and loading them back (DESIGN.md §1)."""

from gcl.datasets.lerobot_io import DemoDataset, Episode, load_dataset, write_dataset

__all__ = ["DemoDataset", "Episode", "load_dataset", "write_dataset"]
