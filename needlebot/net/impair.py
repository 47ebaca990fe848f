"""Impairments on the wire: the link's channel model applied to outgoing datagrams.

As Linux netem does on an interface, the sender keeps a delay queue: each datagram handed to
:meth:`Impairment.send` is lost, or held for the delay the channel model
(:class:`~needlebot.link.ChannelParams`) draws for it, and is put on the socket by
:meth:`Impairment.flush` when that delay has passed. Without an impairment (the channel model's
defaults) a datagram goes out at once.
"""

from __future__ import annotations

import socket

from needlebot.link.channel import Channel, ChannelParams

Address = tuple[str, int]


class Impairment:
    """The outgoing delay queue of one sender.

    Args:
        params: the channel model of this direction.
        seed: seed of its random draws.
        t0_s: the sender's clock at the start (s); the model's drift runs from there.
    """

    def __init__(self, params: ChannelParams, seed: int, t0_s: float) -> None:
        self.params = params
        self._channel = Channel(params, seed)
        self._t0 = float(t0_s)
        self._direct = params == ChannelParams()

    def send(self, sock: socket.socket, t_s: float, data: bytes, to: Address) -> None:
        """Send ``data`` to ``to`` at the sender's time ``t_s`` (s), through the impairment."""
        if self._direct:
            self._channel.sent += 1
            _sendto(sock, data, to)
            return
        self._channel.send(t_s - self._t0, (data, to))
        self.flush(sock, t_s)

    def flush(self, sock: socket.socket, t_s: float) -> None:
        """Put on the socket every datagram whose delay has passed by ``t_s`` (s)."""
        for _, (data, to) in self._channel.due(t_s - self._t0):
            _sendto(sock, data, to)

    def next_due_s(self) -> float | None:
        """When the next held datagram is due (s, the sender's clock), or None."""
        t = self._channel.next_arrival_s()
        return None if t is None else t + self._t0

    @property
    def sent(self) -> int:
        """Datagrams handed to the impairment."""
        return self._channel.sent

    @property
    def lost(self) -> int:
        """Datagrams the impairment dropped."""
        return self._channel.lost


def _sendto(sock: socket.socket, data: bytes, to: Address) -> None:
    try:
        sock.sendto(data, to)
    except OSError:
        pass  # a full buffer or an unreachable peer loses the datagram, as the network would
