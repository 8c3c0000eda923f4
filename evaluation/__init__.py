"""Evaluation support for combrl: the best-known score store shared by learners and planners."""

from .store import (
    APPLICATION_ID,
    DEFAULT_STORE_PATH,
    SCHEMA_VERSION,
    BestKnown,
    BestKnownStore,
    EpisodeRow,
    StoreError,
)

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_STORE_PATH",
    "SCHEMA_VERSION",
    "BestKnown",
    "BestKnownStore",
    "EpisodeRow",
    "StoreError",
]
