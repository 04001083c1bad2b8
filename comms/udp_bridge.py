"""The MAVLink UDP bridge for ground stations (`fleet run --mavlink-udp HOST:PORT`): every
step, every aircraft's HEARTBEAT and ADSB_VEHICLE (VALID_COORDS set, tslc 1 s, unsigned, since
a ground station holds no run key) go to HOST:PORT as UDP datagrams, so QGroundControl or
MAVProxy shows the traffic. Sending never blocks or fails the run: errors are counted."""

from __future__ import annotations

import socket


def parse_hostport(text: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); ValueError naming what is wrong."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{text!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: the port {port!r} is not a number") from None
    if not 0 < p < 65536:
        raise ValueError(f"{text!r}: the port must be 1-65535")
    return host.strip("[]"), p


class UdpBridge:
    def __init__(self, host: str, port: int) -> None:
        self.addr = (host, int(port))
        self.sock = socket.socket(
            socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM
        )
        self.sock.setblocking(False)
        self.sent = 0
        self.errors = 0

    def __call__(self, frames: bytes) -> None:
        try:
            self.sock.sendto(frames, self.addr)
            self.sent += 1
        except OSError:  # no listener, buffer full, unreachable: the run goes on
            self.errors += 1

    def close(self) -> None:
        self.sock.close()


__all__ = ["UdpBridge", "parse_hostport"]
