"""The zarr v3 store of preprocessed sequences, one concern a module.

- :mod:`~hapose.store.schema`: the layout, the per-scan hashes and the fingerprints.
- :mod:`~hapose.store.location`: where a store lives (a folder, a URL, a zip file) and its one-line
  errors; :mod:`~hapose.store.remote`: zarr's store for URLs; :mod:`~hapose.store.transport`:
  a URL's transport failures told from damage.
- :mod:`~hapose.store.reader`: :class:`PoseStore`, a store opened for reading;
  :mod:`~hapose.store.sequence`: :class:`StoredSequence`, its checked reads.
- :mod:`~hapose.store.summary`: what ``inspect`` shows; :mod:`~hapose.store.verify`: ``inspect --verify``.
- :mod:`~hapose.store.writer`: :class:`StoreWriter`, creating, replacing and completing a store;
  :mod:`~hapose.store.layout`: a new sequence's arrays; :mod:`~hapose.store.resume`: what is left
  to write; :mod:`~hapose.store.shard`: :func:`write_shard`, the dask task;
  :mod:`~hapose.store.consolidate`: the metadata URL readers open; :mod:`~hapose.store.lock`:
  one writer per store.
- :mod:`~hapose.store.publish`: copying a finished store to where others read it.
- :mod:`~hapose.store.advice`: every error text that tells the user which ``hapose`` command to run.
- :mod:`~hapose.store.nodes`: typed access to zarr's groups and arrays.
"""

from hapose.store.layout import SequenceMeta
from hapose.store.lock import StoreLock
from hapose.store.reader import PoseStore
from hapose.store.schema import SCHEMA_VERSION
from hapose.store.sequence import StoredSequence
from hapose.store.shard import write_shard
from hapose.store.writer import StoreWriter

__all__ = ["SCHEMA_VERSION", "PoseStore", "SequenceMeta", "StoreLock", "StoreWriter", "StoredSequence", "write_shard"]
