"""What the store's error lines tell the user to run: every text that names a ``hapose`` command or
option lives here, so the storage code stays free of the CLI and the advice is found in one place.

Each function or constant is the end of an error line (after ``"; "``) or a clause of one; the
lines themselves are written where the error is raised.
"""

from __future__ import annotations

from typing import Any

# --- a store that is not there, or not finished ------------------------------------------------------

#: For a location where no store is.
CREATE_STORE = "create a store with 'hapose preprocess'"
#: For a sequence an interrupted preprocess left incomplete.
FINISH_SEQUENCE = "re-run 'hapose preprocess' with the same arguments to finish it"
#: For a store without any complete sequence (what ``hapose publish`` copies).
FINISH_STORE = "finish it with 'hapose preprocess' first"
#: For a store of a newer schema than this hapose reads.
UPGRADE = "upgrade hapose to read it"

# --- writing: another store, another schema, a lock ---------------------------------------------------

#: For a store (or sequence) of another schema or source that a writer would have to replace.
NEW_STORE_OR_OVERWRITE = "write to a new store or pass --overwrite"
#: For a store of another preprocessing config.
NEW_STORE_OR_REPLACE = "write to a new store or pass --overwrite to replace it"


def older_schema_warning(location: str, version: int, current: int) -> str:
    """The warning for a store of an older schema, written on in its own schema: what it lacks
    and how to get the current one."""
    lacks = ("per-scan digests: its scans are checked with sha256 on read, slower for large "
             "padding.max_points, and it keeps no ground for --refine icp") if version < 2 else (
             "the ground points that --refine icp registers")
    return (f"{location} has store schema {version} (an older hapose's, without {lacks}): it is written on in "
            f"schema {version}; preprocess into a new store for schema {current}")


def locked_without_record(display: str) -> str:
    """For a lock file that holds no valid record: what to do if no writer is running."""
    return f"if no 'hapose preprocess' is writing it, delete {display} and run again"


def locked_by_holder(display: str) -> str:
    """For a lock held by another process: wait, or delete a dead holder's lock."""
    return f"wait for it to finish, or if that process is no longer running, delete {display} and run again"


# --- where a store can live ---------------------------------------------------------------------------

#: For writing to a zip store.
ZIP_IS_READ_ONLY = "preprocess into a folder, then 'hapose publish' it to a .zip"
#: Where a zip store comes from (for one that does not exist).
ZIP_ORIGIN = "a zip store is a file written by 'hapose publish'"
#: For writing to an ``http(s)://`` store.
HTTP_IS_READ_ONLY = "preprocess into a folder or an s3:// URL, then serve that"
#: For a bucket that does not exist.
CREATE_BUCKET = "create it first (or check --storage-option endpoint_url and the credentials)"
#: For a copy that does not match its source.
PUBLISH_AGAIN = "publish again"


def remote_advice(location: str) -> str:
    """What to check when a URL store cannot be reached."""
    # imported here: hapose.store.location imports this module
    from hapose.store.location import is_read_only_url

    if is_read_only_url(location):
        return "check the URL and that its server is up (docs/scale-out.md)"
    return "check the URL, --storage-option endpoint_url and the credentials (docs/scale-out.md)"


# --- damage -------------------------------------------------------------------------------------------


def rebuild_advice(location: str, name: str, attrs: dict[str, Any]) -> str:
    """What to run to rebuild sequence ``name`` of a store: preprocess it again with the store's
    config (named by preset when one matches), ``--overwrite`` replacing only that sequence.

    Args:
        location: the store's location.
        name: the sequence.
        attrs: the store's root attributes (its ``config_fingerprint``).
    """
    from hapose.config import PRESET_DIR, config_fingerprint
    from hapose.errors import HaposeError
    from hapose.preprocess.config import load_preprocess_config

    for preset in sorted(PRESET_DIR.glob("*.yaml")):
        try:
            if config_fingerprint(load_preprocess_config(preset.stem)) == attrs.get("config_fingerprint"):
                return (f"rebuild it with 'hapose preprocess KITTI_ROOT {location} --sequences {name} --overwrite "
                        f"--config {preset.stem}'")
        except HaposeError:
            continue  # a training preset
    return (
        f"rebuild it with 'hapose preprocess KITTI_ROOT {location} --sequences {name} --overwrite --config CONFIG', "
        f"CONFIG holding the store's preprocess_config ('hapose inspect {location} --json' shows it)"
    )


def damage_advice(location: str, name: str, attrs: dict[str, Any], check: bool = True) -> str:
    """What to do about a damaged sequence: check the whole store (``check``), rebuild the sequence."""
    rebuild = rebuild_advice(location, name, attrs)
    if not check:
        return rebuild
    return f"check the store with 'hapose inspect {location} --verify' and {rebuild}"
