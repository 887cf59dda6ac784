"""Safe and distinct keys made from the ids of the people of a result, for Meshcat node names and file names."""

from __future__ import annotations

import re
from collections.abc import Sequence

from casadi_hri.limits import MAX_PERSON_ID_CHARS

RESERVED_KEYS = ("truth", "prediction", "ellipsoids")  # the designated person's nodes under human/ in the replay


def person_keys(ids: Sequence[str]) -> list[str]:
    """A safe and distinct key per person id, for Meshcat node names and file names (``human_<key>.csv``).

    A key has only ``[A-Za-z0-9_-]`` (any other character becomes ``_``) and at most MAX_PERSON_ID_CHARS of them; one
    that repeats an earlier key (ignoring case, as some file systems do) or names one of the designated person's
    replay nodes (truth, prediction, ellipsoids) gets the suffix ``-<n>``, n from the id's position on.
    """
    used, keys = set(RESERVED_KEYS), []
    for position, text in enumerate(ids):
        base = key = re.sub(r"[^A-Za-z0-9_-]", "_", str(text))[:MAX_PERSON_ID_CHARS] or "_"
        suffix = position
        while key.lower() in used:
            key, suffix = f"{base}-{suffix}", suffix + 1
        used.add(key.lower())
        keys.append(key)
    return keys
