"""The zarr v3 store of preprocessed sequences: schema, writer, reader, integrity checks, write lock."""

from hapose.store.lock import StoreLock
from hapose.store.reader import PoseStore
from hapose.store.schema import SCHEMA_VERSION
from hapose.store.sequence import StoredSequence
from hapose.store.writer import SequenceMeta, StoreWriter, write_shard

__all__ = ["SCHEMA_VERSION", "PoseStore", "SequenceMeta", "StoreLock", "StoreWriter", "StoredSequence", "write_shard"]
