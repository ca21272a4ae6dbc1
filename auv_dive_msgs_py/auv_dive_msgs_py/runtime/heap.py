"""The cyclic garbage collector kept off the objects made before the loop (issue 24, real time).

CPython's collector runs when allocations pass its thresholds, inside whatever code is
running then: in a control loop, inside a step.  A full (generation 2) pass walks every
tracked object; after the imports of a loop process (numpy, scipy, the models) that is
about 43,000 objects and 38 ms of CPU here, four sample periods.  Measured: the plant
cards (docs/scorecard/plants/, two workers) each had one or two MPC steps of 19-35 ms of
thread CPU time, on runs whose slowest step alone is 2-3 ms, the collector's pass landing in
a step.  ``gc.freeze`` moves every object that exists to a permanent generation the
collector does not walk: a later pass walks only what the loop made since (the per-step
objects are freed by reference counting as before, so nothing else changes).

* ``freeze_startup()``: once, after a node is built (``loop.node_main``); the process
  lives as long as the node.
* ``frozen_heap()``: around the in-process loop (``auv_dive_sim.runner.simulate``); the
  objects go back to the collector at the end, so a worker running many loops frees the
  cycles of each one.
"""
from __future__ import annotations

import contextlib
import gc

__all__ = ["freeze_startup", "frozen_heap"]


def freeze_startup() -> None:
    """Move every object made so far out of the collector's passes (the start-up heap)."""
    gc.freeze()


@contextlib.contextmanager
def frozen_heap():
    """``freeze_startup`` for a block; the frozen objects are the collector's again after it."""
    freeze_startup()
    try:
        yield
    finally:
        gc.unfreeze()
