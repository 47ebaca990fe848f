"""The receivers' guard: what is counted and dropped before a packet is used.

A datagram is *malformed* when :func:`needlebot.net.wire.decode` refuses it, *foreign* when it
belongs to another session (or comes from another address than the session's peer), a
*duplicate* when its sequence number was seen within the last :data:`WINDOW` packets of its
type, and *replayed* when it is older than that window (an old packet sent again).
"""

from __future__ import annotations

from collections import Counter

from needlebot.net.wire import Header, PacketType

#: Sequence numbers remembered per packet type (reordering reaches far less than this).
WINDOW = 1024


class PacketGuard:
    """Per-type sequence windows of one session, and the counts of what was dropped."""

    def __init__(self) -> None:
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
    def total(self) -> int:
        """Packets dropped so far, whatever the reason."""
        return sum(self.dropped.values())
