"""Budgets of the served instrument's handling time, shared by its faces (lfa-zmq and SECoP).

A :class:`Budget` is a token bucket of seconds: it refills at ``rate`` seconds per second up to
``burst``, and what a request cost (its handling time, and the bytes it moved at
:data:`BYTE_COST`) is taken out of it; a debt is kept for at most about a second of the rate that
repays it.  A peer whose budget is spent is answered later (SECoP: its lines wait) or briefly
(lfa-zmq: ``IsBusy``), never at the clock's or its neighbours' expense.
"""

from __future__ import annotations

from dataclasses import dataclass

TURN_BUDGET = 0.01  # s of request handling per turn of the server's loop before the clock runs again
PEER_RATE = 0.05  # s of handling time per wall second one peer may use (its share of a core)
PEER_BURST = 0.02  # s: the most a peer may use at once
OBSERVERS_RATE = 0.2  # s per s, all lfa-zmq observers together
#: handling time charged per byte a request brings or its reply takes (s/B): moving bytes costs the
#: server's I/O thread and the kernel as much as a request costs its loop (a 10 MB fetch counts as
#: 20 ms), so that fetches cannot move hundreds of MB/s past the budgets
BYTE_COST = 2e-9


@dataclass
class Budget:
    """Seconds of handling a peer may still use (negative: in debt), refilled at ``rate``."""

    tokens: float = PEER_BURST
    stamp: float = 0.0
    rate: float = PEER_RATE
    burst: float = PEER_BURST

    def refill(self, now: float) -> float:
        """The tokens at ``now`` (monotonic s)."""
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        return self.tokens

    def spend(self, seconds: float) -> None:
        self.tokens = max(self.tokens - seconds, -self.rate)


__all__ = ["Budget", "TURN_BUDGET", "PEER_RATE", "PEER_BURST", "OBSERVERS_RATE", "BYTE_COST"]
