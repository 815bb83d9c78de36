"""Atomic file writes for the filterbank exporters (:mod:`.fbh5`, :mod:`.fil`).

A temporary file beside the target is written and then renamed into place, so a failure
never leaves a half-written file.
"""
from __future__ import annotations

import os
import uuid


def atomic_write(path, write):
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    Returns ``path`` (a str). The temporary file is removed if ``write`` fails; a missing
    parent directory is a one-line ValueError.
    """
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"out: directory {parent} does not exist")
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path
