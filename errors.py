"""The kinds of error rths raises, and the exit status the ``rths`` command maps each to.

Library code raises these where a user's input is read (``ValueError`` stays the error of a bad
argument to a function); the command line prints one line naming the cause and exits with
:data:`EXIT_CODES` of the kind.  Any other exception is a bug: the command line shows its
traceback and exits with status 1.

========================  ====  =========================================================
kind                      exit  meaning
========================  ====  =========================================================
``UserError``             2     a mistake in the user's input (a flag, a field, a file)
``LinkSilentError``       1     a CAN node or a zenoh peer went silent: the test aborted
``ProtocolError``         1     a peer answered out of protocol (wrong device, counter, layout)
========================  ====  =========================================================
"""

from __future__ import annotations

__all__ = ["RthsError", "UserError", "LinkSilentError", "ProtocolError", "EXIT_CODES", "exit_code", "did_you_mean"]


class RthsError(Exception):
    """Base of the errors rths reports as one line."""


class UserError(RthsError, ValueError):
    """A mistake in the user's input: a flag, a field of a test definition, a file."""


class LinkSilentError(RthsError, RuntimeError):
    """A link went silent: a CAN node's heartbeat or a zenoh peer's liveliness token."""


class ProtocolError(RthsError, RuntimeError):
    """A peer answered out of protocol: wrong device type, skipped counter, unknown layout."""


#: exit status of the ``rths`` command for each error kind
EXIT_CODES: dict[type[BaseException], int] = {UserError: 2, LinkSilentError: 1, ProtocolError: 1}


def exit_code(exc: BaseException) -> int:
    """The exit status for ``exc`` (2 for user mistakes, 1 for aborted tests and anything else)."""
    for kind, code in EXIT_CODES.items():
        if isinstance(exc, kind):
            return code
    return 1


def did_you_mean(word: str, choices) -> str:
    """``" (did you mean 'x'?)"`` when ``word`` is close to one of ``choices``, else ``""``: the
    hint a misspelled command, flag, controller, option or scenario gets in its one line."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
