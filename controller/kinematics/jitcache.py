"""Keep numba's on-disk cache of the compiled kinematics consistent with the source.

numba (``cache=True``) keys a cached function on its own file's timestamp only: when a function
it calls in another module changes, the stale machine code is still loaded. The kinematics
modules call each other, so this module, imported first by the package, hashes all of their
source and drops every cached kernel of the package when the hash changes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_DIR = Path(__file__).resolve().parent
_STAMP = "kinematics-source.sha256"


def source_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(_DIR.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def drop_stale_cache() -> None:
    """Delete ``__pycache__/*.nbi|*.nbc`` of this package if the source changed since they were made."""
    cache = _DIR / "__pycache__"
    digest = source_digest()
    stamp = cache / _STAMP
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            f.unlink(missing_ok=True)
        stamp.write_text(digest)
    except OSError:
        # A read-only install: numba then caches elsewhere (or not at all); nothing to drop here.
        pass


drop_stale_cache()
