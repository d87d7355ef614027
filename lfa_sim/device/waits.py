"""The pending ``wait_until`` of the device's clients (lfa-zmq 1.1): answered once instrument
time reaches their target, or with an error once their session ends; bounded per client and
dropped with their client."""

from __future__ import annotations

import heapq
import itertools

from lfa_protocol import LFAError

from .tables import MAX_WAIT, WAITS_PER_PEER


class Waits:
    def __init__(self):
        self._pending: dict = {}  # peer -> {request id: version}
        self._due: list = []  # a heap of (target time, order, peer, id, version)
        self._order = itertools.count()
        self._ended: list = []  # (peer, id, version) of waits whose session ended

    def add(self, peer, rid, t: float, now: float, v: str) -> None:
        """Wait ``peer``'s request ``rid`` until instrument time ``t`` (s; ``now`` is the time now);
        a repeated id from a peer waits once."""
        mine = self._pending.get(peer, {})
        if rid in mine:
            return
        if len(mine) >= WAITS_PER_PEER:
            raise LFAError(
                "IsBusy",
                f"this client has {len(mine)} waits pending already (at most {WAITS_PER_PEER})",
                "value",
            )
        if t > now + MAX_WAIT:
            raise LFAError(
                "RangeError", f"value = {t!r}: at most {MAX_WAIT:g} s of instrument time ahead", "value"
            )
        mine[rid] = v
        self._pending[peer] = mine
        heapq.heappush(self._due, (float(t), next(self._order), peer, rid, v))

    def end_session(self) -> None:
        """The session ended: every pending wait is answered with an error."""
        self._ended += [(peer, rid, v) for peer, mine in self._pending.items() for rid, v in mine.items()]
        self._pending, self._due = {}, []

    def forget(self, peer) -> None:
        """A client went away: its pending waits are dropped (their replies would go nowhere);
        the heap of due times is rebuilt when most of it is such dropped waits."""
        if self._pending.pop(peer, None) is None:
            return
        live = sum(len(m) for m in self._pending.values())
        if len(self._due) > 2 * live + 1024:
            self._due = [w for w in self._due if w[3] in self._pending.get(w[2], ())]
            heapq.heapify(self._due)

    def due(self, now: float) -> list:
        """``(peer, id, version, value, error)`` of the waits over at instrument time ``now``:
        their time reached, or their session ended (an error then)."""
        out = [(peer, rid, v, None, LFAError("SessionChanged", "the session changed while waiting", "value"))
               for peer, rid, v in self._ended]  # fmt: skip
        self._ended = []
        while self._due and self._due[0][0] <= now:
            _, _, peer, rid, v = heapq.heappop(self._due)
            mine = self._pending.get(peer)
            if mine is None or mine.pop(rid, None) is None:
                continue  # its client went away
            if not mine:
                del self._pending[peer]
            out.append((peer, rid, v, {"t": now}, None))
        return out
