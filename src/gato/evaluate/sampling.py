"""Restricted action sampling lives in :mod:`gato.inference.sampling` (shared with ``gato.vl``); this name stays."""

from gato.inference.sampling import DECODES, sample_restricted

__all__ = ["DECODES", "sample_restricted"]
