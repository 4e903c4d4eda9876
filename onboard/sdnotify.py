"""systemd's notify protocol, without a dependency: READY, STATUS and the watchdog.

Under ``Type=notify`` systemd sets ``NOTIFY_SOCKET`` (a unix datagram socket, ``@`` for the
abstract namespace) and, with ``WatchdogSec=``, ``WATCHDOG_USEC``. Outside systemd every call
is a no-op.
"""

from __future__ import annotations

import os
import socket

__all__ = ["notify", "watchdog_period_s"]


def notify(**fields: str) -> bool:
    """``notify(READY="1", STATUS="surveying")``; False when not under systemd."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):
        addr = "\0" + addr[1:]
    msg = "\n".join(f"{k}={v}" for k, v in fields.items()).encode()
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        try:
            s.sendto(msg, addr)
        except OSError:
            return False
    return True


def watchdog_period_s() -> float | None:
    """How often to send WATCHDOG=1 (a third of the watchdog timeout), or None if unset."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec or (os.environ.get("WATCHDOG_PID") not in (None, str(os.getpid()))):
        return None
    return int(usec) / 1e6 / 3
