"""Deterministic exclusive prefix sum of i32 counts (blocked two-level scan).

Taichi's ``PrefixSumExecutor`` refuses the CPU backend (docs/pitfalls.md), so the neighbour grid's
counting sort and the adaptivity's split/compaction share this one: block sums in parallel, a
serial scan of the (few) block sums, then each block in parallel. Integer-only, so every backend
gives the same result; this is the one place to swap in a device scan for GPUs.
"""
import taichi as ti

SCAN_BLOCK = 1024


@ti.data_oriented
class BlockScan:
    """``count[0:m]`` -> ``offset[0:m+1]`` with ``offset[k] = sum(count[:k])``.

    Shapes: count (capacity,), offset (capacity + 1,), i32.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        c = max(self.capacity, 1)
        self.count = ti.field(ti.i32, c)
        self.offset = ti.field(ti.i32, c + 1)
        self._block = ti.field(ti.i32, (c + SCAN_BLOCK - 1) // SCAN_BLOCK + 1)

    def run(self, m: int) -> int:
        """Scan the first ``m`` counts; returns the total (one device sync)."""
        nb = (m + SCAN_BLOCK - 1) // SCAN_BLOCK
        self._k_blocks(m, nb)
        self._k_block_sums(nb)
        self._k_apply(m, nb)
        return int(self.offset[m])

    @ti.kernel
    def _k_blocks(self, m: ti.i32, nb: ti.i32):
        for b in range(nb):
            s = 0
            for k in range(SCAN_BLOCK):
                i = b * SCAN_BLOCK + k
                if i < m:
                    s += self.count[i]
            self._block[b] = s

    @ti.kernel
    def _k_block_sums(self, nb: ti.i32):
        ti.loop_config(serialize=True)
        for _ in range(1):
            acc = 0
            for k in range(nb):
                s = self._block[k]
                self._block[k] = acc
                acc += s
            self._block[nb] = acc

    @ti.kernel
    def _k_apply(self, m: ti.i32, nb: ti.i32):
        for b in range(nb):
            acc = self._block[b]
            for k in range(SCAN_BLOCK):
                i = b * SCAN_BLOCK + k
                if i < m:
                    self.offset[i] = acc
                    acc += self.count[i]
        self.offset[m] = self._block[nb]


__all__ = ["BlockScan", "SCAN_BLOCK"]
