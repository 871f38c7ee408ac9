"""Long simulation runs: the cyclic garbage collector leaves alone what existed before the run."""

from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def setup_frozen():
    """During the block, the objects alive at its start (the network's set-up, its caches, the
    caller's data) are exempt from the cyclic GC (``gc.freeze``), so that its full collections only
    traverse what the run creates; they are handed back to the GC at the end. Inside a block that
    froze already (or after someone else's ``gc.freeze``), nothing more is done."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
