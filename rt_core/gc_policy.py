"""Garbage-collector policy of the group's processes outside the hard loop.

CPython's full (generation 2) collection scans every tracked object. After start-up a process
holds tens of thousands of them (modules, models, lookup tables) that live as long as it does, so
a full collection costs tens of milliseconds at a moment set by allocation counts: in the
planner a 37 ms collection fell inside the plan of soak step 493 (the plan's budget is 20 ms).

``freeze_startup_heap()`` collects once and moves everything alive to the permanent generation
(``gc.freeze``): later collections scan only what the process made since, and reference counting
still frees frozen objects that become unreachable (only cycles among them are never collected,
and start-up objects do not become garbage). The hard loop goes further (``rt_loop``: frozen and
disabled); the planner disables automatic collection and collects after each plan, when it has a
step's time until the next request (``collect_when_idle``).
"""

from __future__ import annotations

import gc


def freeze_startup_heap() -> int:
    """Collect, then freeze what is alive; returns the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def collect_when_idle() -> int:
    """A full collection at a moment the caller chose; returns the number of objects freed."""
    return gc.collect()
