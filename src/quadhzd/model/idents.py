"""CasADi function names from user names.

A cycle's or a domain's name is the user's (``D 1``, ``swing/FL``, ``Dé``, ``1st``): it is kept
for display, file metadata and messages.  A CasADi function name must start with a letter and
hold only ASCII letters, digits and single underscores (and not be ``null``, ``jac`` or
``hess``); :func:`casadi_name` derives one from the parts, unchanged when they already make a
valid name, else sanitized with a short hash of the original so that two names that differ only
in the replaced characters (``D-1``, ``D 1``) still get different identifiers.
"""

import hashlib
import re

_VALID = re.compile(r"[A-Za-z](?:_?[A-Za-z0-9])*")
_KEYWORDS = {"null", "jac", "hess"}


def casadi_name(*parts) -> str:
    """A valid CasADi function name for the parts joined by ``_`` (each a str)."""
    raw = "_".join(str(p) for p in parts)
    if _VALID.fullmatch(raw) and raw not in _KEYWORDS:
        return raw
    digest = hashlib.sha256(raw.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    safe = re.sub(r"[^A-Za-z0-9]+", "_", raw).strip("_")
    return f"{'f_' if not safe[:1].isalpha() else ''}{safe}{'_' if safe else ''}h{digest}"
