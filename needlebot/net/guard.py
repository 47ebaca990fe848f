"""The receivers' guard: what is counted and dropped before a packet is used.

A datagram is *malformed* when :func:`needlebot.net.wire.decode` refuses it, *foreign* when it
belongs to another session (or comes from another address than the session's peer), a
*duplicate* when its sequence number was seen within the last :data:`WINDOW` packets of its
type, and *replayed* when it is older than that window (an old packet sent again).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection

from needlebot.net.wire import Body, Header, PacketType, WireError, decode

Address = tuple[str, int]

#: Sequence numbers remembered per packet type (reordering reaches far less than this).
WINDOW = 1024


class PacketGuard:
    """Per-type sequence windows of one session, and the counts of what was received and
    dropped. A receiver :meth:`open` s each datagram, answers a HELLO where it takes one, and
    uses only what :meth:`admit` lets through."""

    def __init__(self) -> None:
        self.received = 0
        self.dropped: Counter[str] = Counter()
        self._newest: dict[PacketType, int] = {}
        self._seen: dict[PacketType, set[int]] = {}

    def reset(self) -> None:
        """A new session: the windows start again (the counts are kept)."""
        self._newest.clear()
        self._seen.clear()

    def drop(self, reason: str) -> None:
        """Count a packet dropped for ``reason``."""
        self.dropped[reason] += 1

    def open(self, data: bytes) -> tuple[Header, Body] | None:
        """The packet in datagram ``data`` (counted received), or None when it is malformed
        (counted ``malformed_<kind>``, the :class:`~needlebot.net.wire.WireError`'s kind)."""
        self.received += 1
        try:
            return decode(data)
        except WireError as exc:
            self.drop(f"malformed_{exc.kind}")
            return None

    def admit(
        self,
        header: Header,
        sender: Address,
        session: int,
        peer: Address | None,
        kinds: Collection[PacketType],
    ) -> bool:
        """Whether a packet from ``sender`` is of the ``session`` with ``peer`` (None: no
        session yet), of a kind this receiver takes (``kinds``), and new in its sequence;
        counts it ``foreign`` (or as :meth:`accept` does) when not."""
        if peer is None or header.session != session or sender != peer:
            self.drop("foreign")
            return False
        if header.type not in kinds:
            self.drop("foreign")  # a kind that does not travel this way
            return False
        return self.accept(header)

    def accept(self, header: Header) -> bool:
        """Whether the packet is new in its session's sequence; counts it when not."""
        kind, seq = header.type, header.seq
        newest = self._newest.get(kind, -1)
        seen = self._seen.setdefault(kind, set())
        if seq <= newest - WINDOW:
            self.drop("replayed")
            return False
        if seq in seen:
            self.drop("duplicate")
            return False
        seen.add(seq)
        if seq > newest:
            self._newest[kind] = seq
            if len(seen) > 2 * WINDOW:
                floor = seq - WINDOW
                self._seen[kind] = {s for s in seen if s > floor}
        return True

    @property
    def malformed(self) -> int:
        """Datagrams that were not packets of the format."""
        return sum(v for k, v in self.dropped.items() if k.startswith("malformed"))

    def counts(self) -> dict[str, int | dict[str, int]]:
        """The summary's ``received``, ``malformed`` and ``dropped`` (by reason)."""
        dropped = dict(self.dropped)
        return {"received": self.received, "malformed": self.malformed, "dropped": dropped}

    @property
    def total(self) -> int:
        """Packets dropped so far, whatever the reason."""
        return sum(self.dropped.values())
