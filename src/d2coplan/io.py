"""Former name of :mod:`d2coplan.files` (atomic, checksummed files), kept as a public facade."""

from .files import (
    ORPHAN_AGE_S,
    TMP_SUFFIX,
    atomic_save,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    clean_orphans,
    jsonable,
)

__all__ = [
    "ORPHAN_AGE_S",
    "TMP_SUFFIX",
    "atomic_save",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "clean_orphans",
    "jsonable",
]
