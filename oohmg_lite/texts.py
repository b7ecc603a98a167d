"""What the kit accepts as a text: one check, used by the teacher, pose prompts, text-to-motion and the CLI.

A text is a non-empty string of valid UTF-8 with something visible in it (not only whitespace, zero-width
spaces or direction marks), at most ``MAX_TEXT_CHARS`` long; a batch is a non-empty list of them.
"""
from __future__ import annotations

import unicodedata

from .errors import OohmgError

MAX_TEXT_CHARS = 1000


def check_texts(texts, labels=None) -> list[str]:
    """Validate a batch of texts: a non-empty list of valid-UTF-8 strings with something visible in each
    (not only whitespace, zero-width spaces or direction marks), of at most ``MAX_TEXT_CHARS``. An error
    names a text ``texts[i]``, or ``labels[i]`` where given (the CLI's "FILE line 4", "TEXT 2")."""
    if isinstance(texts, str) or not isinstance(texts, (list, tuple)):
        raise OohmgError(f"texts must be a list of strings, got {type(texts).__name__}")
    if len(texts) == 0:
        raise OohmgError("texts is an empty list: give at least one text")
    for i, t in enumerate(texts):
        name = labels[i] if labels is not None else f"texts[{i}]"
        if not isinstance(t, str):
            raise OohmgError(f"{name} must be a string, got {type(t).__name__}")
        if not t.strip():
            raise OohmgError(f"{name} is empty or only whitespace")
        try:
            t.encode("utf-8")  # a command line hands undecodable bytes over as lone surrogates
        except UnicodeEncodeError as e:
            raise OohmgError(f"{name} is not valid UTF-8 (an invalid byte at character {e.start + 1})") from None
        if all(c.isspace() or unicodedata.category(c) == "Cf" for c in t):
            raise OohmgError(f"{name} has only invisible characters ({ascii(t)})")
        if len(t) > MAX_TEXT_CHARS:
            raise OohmgError(f"{name} has {len(t)} characters; the limit is {MAX_TEXT_CHARS}")
    return list(texts)
