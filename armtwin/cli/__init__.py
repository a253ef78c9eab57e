"""The ``armtwin`` command line.

Every command group lives in its own module with a ``register(subparsers)`` function. User
errors (``ArmtwinError``, bad arguments) print one line ``armtwin: error: ...`` to stderr and
exit with status 2; nothing else imports this package.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import signal
import sys
import threading
from types import FrameType
from typing import Any, Callable

from armtwin import __version__
from armtwin.errors import ArmtwinError

#: command-group modules, in the order their commands appear in ``armtwin --help``
GROUPS = ("demo", "robot", "plan", "ident", "hil", "view", "emulate")


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error as a single line and exits 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        hint = f" (see '{self.prog} --help')"
        sys.stderr.write(f"armtwin: error: {message}{hint}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="armtwin",
        description=(
            "An explainable digital twin for small robot arms: generate URDFs from parameter sets, "
            "check collisions in headless PyBullet, plan in a discrete joint grid, identify link "
            "lengths from measurements, and mirror a real arm."
        ),
        epilog="Run 'armtwin COMMAND --help' for a command's options. Units are SI (m, rad, s).",
    )
    parser.add_argument("--version", action="version", version=f"armtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    for name in GROUPS:
        module = importlib.import_module(f"armtwin.cli.{name}")
        module.register(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where Ctrl-C's KeyboardInterrupt would be, so every command
    stops the arm, closes its log and removes temporary files the same way; the exit status is
    128 + the signal number (143 for SIGTERM)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_as_interrupts():
    """SIGTERM and SIGHUP raise :class:`Terminated` in the main thread for the command's run, and
    SIGINT raises KeyboardInterrupt even where it came in ignored: a shell starts a command run
    with ``&`` (or a script's background job, a CI runner's child) with SIGINT ignored, and Python
    then installs no handler, so ``kill -INT`` would leave the arm running. Stopping is the safe
    direction: an armtwin command always stops the arm on SIGINT."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    wanted: dict[signal.Signals, Callable[[int, FrameType | None], Any]] = {
        signal.SIGTERM: _raise_terminated, signal.SIGHUP: _raise_terminated}
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        wanted[signal.SIGINT] = signal.default_int_handler
    for sig, handler in wanted.items():
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):    # pragma: no cover - not settable here
            pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _quiet_libraries() -> None:
    """Libraries that log through :mod:`logging` (yourdfpy) must not print to stderr: the
    command line reports problems itself, in one line."""
    for name in ("yourdfpy", "trimesh"):
        lg = logging.getLogger(name)      # a handler of its own: logging's last-resort stderr handler stays unused
        if not any(isinstance(h, logging.NullHandler) for h in lg.handlers):
            lg.addHandler(logging.NullHandler())


def _mute_stdout() -> None:
    """After stdout failed (a full disk, a closed pipe): point it at /dev/null so that the
    interpreter's final flush does not print a second error."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``armtwin`` console script; returns the exit status.

    User errors print one line ``armtwin: error: ...`` and give 2 (also an output that cannot be
    written: a full disk, a read-only folder, a full stdout); Ctrl-C gives 130, SIGTERM 143 and
    SIGHUP 129, after the command stopped the arm and closed its files.
    """
    parser = build_parser()
    _quiet_libraries()
    stdout, stderr = sys.stdout, sys.stderr
    sys.stdout = _TaggedStdout(stdout)       # a failing stdout is named as such in the message
    sys.stderr = _Guarded(stderr, "\n\t\r")  # control characters from user strings shown escaped
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as done:          # --help, --version, a usage error
            sys.stdout.flush()
            return int(done.code or 0) if isinstance(done.code, int) or done.code is None else 2
        from armtwin.io import forget_outputs

        forget_outputs()                    # outputs found free are created exclusively, per command
        with _signals_as_interrupts():
            status = int(args.func(args) or 0)
            sys.stdout.flush()
        return status
    except ArmtwinError as exc:
        sys.stderr.write(f"armtwin: error: {_one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        what = "interrupted" if signum == signal.SIGINT else f"terminated by {signal.Signals(signum).name}"
        sys.stderr.write(f"armtwin: {what}\n")
        return 128 + int(signum)
    except BrokenPipeError:
        _mute_stdout()
        return 0
    except OSError as exc:
        # a file or stdout the command could not write (ENOSPC, EROFS, EACCES, EIO, ...)
        target = exc.filename or ("standard output" if getattr(exc, "stdout", False) else None)
        if target == "standard output":
            _mute_stdout()
        why = exc.strerror or str(exc)
        sys.stderr.write(f"armtwin: error: cannot write {target}: {why}; expected room on the device and a "
                         "writable destination\n" if target else f"armtwin: error: {_one_line(why)}\n")
        return 2
    finally:
        sys.stdout, sys.stderr = stdout, stderr


class _Guarded:
    """A text stream whose writes go through :func:`armtwin.text.terminal_safe` (control
    characters escaped but ``keep``); ``raw`` is the stream itself, for the status line's own
    terminal codes."""

    def __init__(self, stream, keep: str = "\n\t"):
        self._stream = stream
        self._keep = keep

    @property
    def raw(self):
        return self._stream

    def write(self, text):
        from armtwin.text import terminal_safe

        return self._stream.write(terminal_safe(text, self._keep) if isinstance(text, str) else text)

    def flush(self):
        return self._stream.flush()

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _TaggedStdout(_Guarded):
    """stdout (guarded), with every OSError it raises marked ``exc.stdout = True``."""

    def write(self, text):
        try:
            return super().write(text)
        except OSError as exc:
            exc.stdout = True     # type: ignore[attr-defined]
            raise

    def flush(self):
        try:
            return self._stream.flush()
        except OSError as exc:
            exc.stdout = True     # type: ignore[attr-defined]
            raise

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _one_line(text: str) -> str:
    """The message as one line of printable text (control characters from user files escaped)."""
    flat = " ".join(text.split())
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in flat)
