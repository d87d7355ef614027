"""The ring of the last data blocks, kept for ``fetch``: bounded in blocks and in bytes."""

from __future__ import annotations

from collections import deque

from lfa_protocol import MAX_FETCH, LFAError

RING_BLOCKS = 600  # blocks kept for fetch (60 s at 10 blocks per second)
RING_BYTES = 256 << 20  # ... and at most these bytes of them (at high sample rates, fewer blocks)
FETCH_BLOCKS = 100  # blocks one fetch returns at most
FETCH_BYTES = MAX_FETCH  # bytes one fetch returns at most (a reply frame holds 64 MiB)


class Ring(deque):
    """``(seq, entry)`` pairs, oldest first: an entry is a block as published (encoded, or a
    dict of arrays). At most :data:`RING_BLOCKS` blocks and :data:`RING_BYTES` bytes (the oldest
    go first)."""

    def __init__(self):
        super().__init__(maxlen=RING_BLOCKS)
        self.bytes = 0

    def keep(self, seq: int, entry) -> None:
        if len(self) == self.maxlen:
            self.bytes -= size_of(self[0][1])
        self.append((seq, entry))
        self.bytes += size_of(entry)
        while self.bytes > RING_BYTES and len(self) > 1:
            self.bytes -= size_of(self.popleft()[1])

    def fetch(self, args: dict) -> list:
        """Blocks ``from_seq`` .. ``to_seq`` (inclusive, at most :data:`FETCH_BLOCKS`) still
        kept, as kept."""
        a, b = args.get("from_seq"), args.get("to_seq")
        for key, v in (("from_seq", a), ("to_seq", b)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise LFAError("WrongType", f"{key} must be a whole number >= 0", key)
        if b < a or b - a >= FETCH_BLOCKS:
            raise LFAError(
                "RangeError", f"to_seq must be from from_seq to from_seq + {FETCH_BLOCKS - 1}", "to_seq"
            )
        if not self or a < self[0][0] or b > self[-1][0]:
            kept = f"{self[0][0]}..{self[-1][0]}" if self else "none"
            raise LFAError("RangeError", f"blocks {a}..{b} are not kept (kept: {kept})", "from_seq")
        first = self[0][0]
        kept = [self[s - first][1] for s in range(a, b + 1)]
        size = sum(size_of(k) for k in kept)
        if size > FETCH_BYTES:
            each = max(1, FETCH_BYTES * len(kept) // size)
            raise LFAError(
                "RangeError", f"blocks {a}..{b} are {size / 2**20:.0f} MiB: a fetch carries at most "
                f"{FETCH_BYTES >> 20} MiB ({each} blocks at this rate)", "to_seq",
            )  # fmt: skip
        return kept


def size_of(entry) -> int:
    """The bytes a ring entry holds: an encoded frame's length, or a block's arrays."""
    if isinstance(entry, (bytes, bytearray, memoryview)):
        return len(entry)
    return sum(v.nbytes for v in entry["channels"].values()) + 64
