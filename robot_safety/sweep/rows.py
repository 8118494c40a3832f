"""What a row of a sweep's ``runs.csv`` says: its booleans and its verdict (sweep and its page)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def violated(row: Mapping[str, Any]) -> bool:
    """A run violates if the TRUE force passed the limit in any episode (learning included)."""
    return int(row["violations_all_episodes"]) > 0


def truthy(value: Any) -> bool:
    """A ``runs.csv`` boolean (``True``/``False`` as written, or a bool)."""
    return value is True or str(value).lower() in ("true", "1")
