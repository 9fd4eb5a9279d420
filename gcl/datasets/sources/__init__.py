"""Readers of demonstration sources; each yields :class:`~gcl.datasets.sources.base.SourceData`."""
