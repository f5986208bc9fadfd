"""The named state layouts, defined in :mod:`flexsat.common.layout` (where the model layer, which may not import
the dynamics, takes them too) and re-exported here under their old name."""

from ..common.layout import AttitudeLayout, MemoryLayout, RatesLayout, StateLayout

__all__ = ["StateLayout", "AttitudeLayout", "RatesLayout", "MemoryLayout"]
