"""``armtwin emulate makeblock``: the Makeblock firmware emulator on a pseudo-terminal, so every
Makeblock command can be tried without a board (:class:`armtwin.bridge.FirmwareEmulator`).

The first line on stdout is the port to pass as ``--port``; ``--port-file F`` also writes it to F,
atomically, once the pseudo-terminal answers (a script waits for F to appear instead of sleeping;
F is removed when the emulator stops). The emulator runs until Ctrl-C or SIGTERM. ``--fault KIND --after S`` injects a fault S seconds after start: ``garble`` (the next
replies fail their checksum), ``silent`` (no more answers), ``reboot`` (READY again, as after a
brown-out), ``unplug`` (the port disappears), ``age`` (READ replies report ``--age MS`` as the
angles' age: negative claims the future, huge the distant past, any text such as ``nan`` is sent
as it is) or ``clock-wrap`` (the board's millisecond clock went back during a read: the unsigned
age wraps to about 49.7 days). ``--count N`` limits the faulty replies (garble: 5, age: all);
``--then silent|garble`` follows at once when they are spent (a lie, then a silent board).
"""

from __future__ import annotations

import signal
import sys
import threading
import time


from .common import add_command, add_force_arg, check_output, int_range, nonnegative_float

FAULTS = ("garble", "silent", "reboot", "unplug", "age", "clock-wrap")
#: replies corrupted by --fault garble
GARBLED_REPLIES = 5
#: the age a board reports whose unsigned millisecond clock went back by a little during a read
WRAPPED_AGE_MS = "4294967290"


def _age_text(text: str) -> str:
    """--age: what the board sends as the age (1..15 printable characters without spaces or '*')."""
    import argparse

    if not 0 < len(text) <= 15 or any(c.isspace() or c == "*" or not 32 < ord(c) < 127 for c in text):
        raise argparse.ArgumentTypeError(f"expected 1..15 printable characters without spaces or '*'; got {text!r}")
    return text


def register(sub) -> None:
    p = add_command(
        sub, "emulate", cmd_emulate, "run a firmware emulator on a pseudo-terminal (try the bridge without a board)",
        "Run the armtwin Makeblock firmware emulator on a pseudo-terminal. The first line printed is the "
        "port to pass to 'armtwin mirror|measure|execute|pick-place ... --backend makeblock --port PORT'; "
        "it runs until Ctrl-C or SIGTERM.", robot=False)
    p.add_argument("device", choices=("makeblock",), help="what to emulate (the Makeblock board)")
    p.add_argument("--gripper", action="store_true", help="the board also answers GRIP OPEN|CLOSE|STATE")
    p.add_argument("--fault", choices=FAULTS, help="inject a fault after --after seconds")
    p.add_argument("--after", type=nonnegative_float, default=5.0, metavar="S",
                   help="seconds from start until --fault (default 5)")
    p.add_argument("--age", type=_age_text, default="-100000", metavar="MS",
                   help="--fault age: the age READ replies report (default -100000: angles 100 s in the future)")
    p.add_argument("--count", type=int_range(1, 10**9, "count"), metavar="N",
                   help="how many replies the fault affects (default: garble 5, age and clock-wrap all)")
    p.add_argument("--then", choices=("silent", "garble"),
                   help="with --count: once the faulty replies are spent, the board goes silent or garbles every reply")
    p.add_argument("--port-file", metavar="FILE",
                   help="also write the port to FILE (atomically, once the board answers; removed when the "
                   "emulator stops): a script waits for FILE instead of sleeping")
    add_force_arg(p, "an existing --port-file (a stale one of an emulator killed hard)")
    p.add_argument("--watchdog-ms", type=int_range(0, 60000, "watchdog-ms"), default=500, metavar="MS",
                   help="the firmware's default watchdog (the host sets its own at connect; default 500)")


def _inject(emu, kind: str, args) -> None:
    if kind == "garble":
        emu.garble_replies = args.count or GARBLED_REPLIES
    elif kind in ("age", "clock-wrap"):
        with emu.lock:
            emu.lie_replies, emu.after_lies = args.count, args.then
            emu.lie_age = args.age if kind == "age" else WRAPPED_AGE_MS
    elif kind == "silent":
        emu.silent = True
    elif kind == "reboot":
        emu.reboot()
    else:
        emu.unplug()


def _remove(path: str) -> None:
    import os

    try:
        os.unlink(path)
    except OSError:
        pass


def cmd_emulate(args) -> int:
    from armtwin.bridge import FirmwareEmulator
    from armtwin.errors import ArmtwinError

    if args.then is not None and (args.count is None or args.fault not in ("age", "clock-wrap")):
        raise ArmtwinError("--then follows a limited lie: expected --fault age or clock-wrap with --count N")
    from armtwin.io import atomic_write

    check_output(args, args.port_file, what="port file")
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    emu = FirmwareEmulator(watchdog_ms=args.watchdog_ms, gripper=args.gripper).start()
    wrote_port_file = False
    try:
        print(emu.port, flush=True)
        if args.port_file:
            atomic_write(args.port_file, emu.port + "\n")     # appears whole, after the pty is up
            wrote_port_file = True
        sys.stderr.write(f"armtwin: emulating a Makeblock board{' with a gripper' if args.gripper else ''} on "
                         f"{emu.port}; Ctrl-C stops\n")
        t0 = time.monotonic()
        pending = args.fault
        while not stop.wait(0.05):
            if pending is not None and time.monotonic() - t0 >= args.after:
                _inject(emu, pending, args)
                sys.stderr.write(f"armtwin: emulator fault injected: {pending}\n")
                pending = None
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        signal.signal(signal.SIGTERM, previous)
        if wrote_port_file:
            _remove(args.port_file)
    after = ""
    if emu.lies_sent:          # what the host sent after the first lie (a safe host: a BRAKE, no MOVE)
        tail = [m.verb for m in emu.received[emu.lies_sent[0]:]]
        after = f"; {len(tail)} after the first lying reply, {tail.count('MOVE')} of them MOVE"
    sys.stderr.write(f"armtwin: emulator stopped ({len(emu.received)} commands received{after})\n")
    return 0
