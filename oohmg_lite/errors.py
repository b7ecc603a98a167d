"""One exception type for every problem a user can cause (bad input, missing files, no OpenGL).

The CLI prints ``OohmgError`` as one line on stderr and exits non-zero; anything else is a bug and keeps
its traceback.
"""


class OohmgError(Exception):
    """A user-facing error: the message names the problem and, where there is one, the fix."""
