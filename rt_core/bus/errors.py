"""The actuator bus's errors: each names what is wrong with the segment or the record."""

from __future__ import annotations


class BusError(RuntimeError):
    """The actuator bus cannot be created, attached or used."""


class BusLayoutError(BusError):
    """The segment (or message) was written with another layout: magic, version, hash or size
    differ."""


class BusInUseError(BusError):
    """A segment with this run id belongs to a live process."""


class StaleSegmentError(BusError):
    """The segment's creator is gone: the segment is left over from a killed run."""
