"""User errors at the command line: one clear line and exit code 2, no traceback.

Bad input (an unknown plug-in name or option, a missing or corrupt dataset, NaN in the
data, a checkpoint of the wrong kind or shape, an unreadable file) is reported by the
code that finds it with a message saying what is wrong and what would be right. The CLIs
(`affordflow.fit`, `affordflow.predict`, the ADL generator) run their `main` through
`run_cli`, which prints that message as one line and exits with 2. Anything else is a
bug and keeps its traceback; `AFFORDFLOW_DEBUG=1` shows the traceback of user errors too.

What counts as a user error: a `UserError`, a command-line parse error, or one of the
exception types affordflow raises for bad input (ValueError, KeyError, TypeError,
FileNotFoundError, FloatingPointError) raised by affordflow's own code. The message is
taken from the innermost such exception of the chain, so an error that jsonargparse or
Lightning wraps while instantiating a class is still reported in affordflow's words.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from typing import Any, Callable

DEBUG_ENV = "AFFORDFLOW_DEBUG"


class UserError(Exception):
    """Bad input that the user can fix; its message says how."""


_INPUT_ERRORS = (UserError, ValueError, KeyError, TypeError, FileNotFoundError, NotADirectoryError, FloatingPointError)
_NOISE = re.compile(r"^(Does not validate against|Subtypes:|Errors:|Given value|Expected a <class 'NoneType'>)")


def _chain(error: BaseException) -> list[BaseException]:
    """error, its cause, the cause's cause, ... (outermost first)."""
    seen: list[BaseException] = []
    while error is not None and error not in seen:
        seen.append(error)
        error = error.__cause__ or error.__context__
    return seen


def _raised_by_affordflow(error: BaseException) -> bool:
    traceback = error.__traceback__
    module = None
    while traceback is not None:
        module = traceback.tb_frame.f_globals.get("__name__", "")
        traceback = traceback.tb_next
    return bool(module) and module.split(".")[0] == "affordflow"


def _text(error: BaseException) -> str:
    if isinstance(error, KeyError) and len(error.args) == 1 and isinstance(error.args[0], str):
        return error.args[0]  # str(KeyError) would add quotes
    return str(error)


def condense_parse_error(message: str) -> str:
    """jsonargparse's multi-line parse errors as one line: the nested keys and the reason."""
    parts = []
    for line in message.splitlines():
        line = line.strip().removeprefix("- ").strip()
        if line and not _NOISE.match(line) and line not in parts:
            parts.append(line.rstrip(":"))
    return ": ".join(parts)


def user_error_message(error: BaseException) -> str | None:
    """The one-line message of the user error in `error`'s chain, or None for a bug."""
    for exc in reversed(_chain(error)):  # innermost first: affordflow's own words
        if isinstance(exc, UserError) or (isinstance(exc, _INPUT_ERRORS) and _raised_by_affordflow(exc)):
            return " ".join(_text(exc).split())
    for exc in _chain(error):
        if isinstance(exc, argparse.ArgumentError):
            return condense_parse_error(str(exc)) + " (--help lists the options)"
    return None


class ArgumentParser(argparse.ArgumentParser):
    """argparse for affordflow's CLIs: a bad command line is a UserError (one line via `run_cli`)
    instead of argparse's usage block and SystemExit; subcommands parse the same way."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        raise UserError(f"{message} (--help lists the options)")


def run_cli(main: Callable[[list[str] | None], Any], argv: list[str] | None = None, prog: str = "affordflow") -> int:
    """Run a CLI's `main(argv)`; a user error becomes one line on stderr and exit code 2."""
    try:
        main(argv)
    except Exception as error:  # noqa: BLE001 - sorted into user errors and bugs below
        debug = os.environ.get(DEBUG_ENV, "") not in ("", "0")
        message = None if debug else user_error_message(error)
        if message is None:
            raise
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    return 0
