"""Batches from a torch DataLoader whose worker processes end with the loop that reads them."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def loader_batches(loader) -> Iterator:
    """``with loader_batches(loader) as batches: for batch in batches: ...``

    The loader's worker processes are stopped when the block is left: at the end, and also when
    it raises or breaks off early. Left to the garbage collector, an iterator abandoned by an
    error lives on with its workers inside the error's traceback (held by whoever keeps the
    error), and its queues are shut down whenever it is collected, in the middle of later work.
    """
    batches = iter(loader)
    try:
        yield batches
    finally:
        # torch stops the workers this way itself once an epoch is read; None with num_workers=0
        shutdown = getattr(batches, "_shutdown_workers", None)
        if shutdown is not None:
            shutdown()
