"""Load-balanced threading of several sequential sensor streams over a few threads.

A physics-mode triad is three independent streams (one per gyro), each strictly sequential (its
state is carried from sample to sample), on fewer threads than streams (3 gyros on 2 cores): one
job per gyro and chunk leaves one thread idle a third of the time. :func:`run_streams` splits
each stream's chunk into ``pieces`` consecutive time blocks and hands the blocks to the threads
in round-robin order over the streams (``(s0, b0), (s1, b0), (s2, b0), (s0, b1), ...``); a thread
that takes block ``b`` of a stream first waits until block ``b - 1`` of that stream is done, so
each stream still runs its blocks in time order with its state carried exactly. With 3 streams,
2 threads and 2 blocks the makespan is 1.5 stream-chunks instead of 2 (McNaughton's bound).

The block boundaries depend on the chunk length, ``pieces`` and ``align`` only, never on the
thread count, and each stream sees the same calls in the same order: the results are
bit-identical for any number of threads.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor


def block_edges(n: int, pieces: int, align: int = 1) -> list[int]:
    """Boundaries ``0 = e_0 < ... < e_P = n`` of at most ``pieces`` near-equal blocks of a chunk of
    ``n`` intervals, interior boundaries on multiples of ``align`` (empty blocks are dropped)."""
    if not (isinstance(pieces, int) and pieces >= 1):
        raise ValueError(f"pieces = {pieces!r} must be an integer >= 1")
    if not (isinstance(align, int) and align >= 1):
        raise ValueError(f"align = {align!r} must be an integer >= 1")
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n = {n!r} must be an integer >= 1")
    edges = [0]
    for k in range(1, pieces):
        e = round(n * k / pieces / align) * align
        if edges[-1] < e < n:
            edges.append(e)
    edges.append(n)
    return edges


def run_streams(
    executor: ThreadPoolExecutor | None,
    threads: int,
    jobs: Sequence[Callable[[int, int], object]],
    edges: Sequence[int],
) -> list[list]:
    """Run ``jobs[j](i0, i1)`` for every stream ``j`` and every block ``[i0, i1)`` of ``edges``,
    each stream's blocks in time order, on ``threads`` workers of ``executor`` (sequentially when
    ``executor`` is None or ``threads == 1``). Returns ``results[j][block]``. The first exception
    raised by a job is re-raised after all workers have stopped."""
    blocks = list(itertools.pairwise(edges))
    tasks = [(j, b) for b in range(len(blocks)) for j in range(len(jobs))]
    results: list[list[object]] = [[None] * len(blocks) for _ in jobs]
    if executor is None or threads <= 1:
        for j, b in tasks:
            results[j][b] = jobs[j](*blocks[b])
        return results
    done = [[threading.Event() for _ in blocks] for _ in jobs]
    errors: list[BaseException] = []
    lock = threading.Lock()
    order = iter(tasks)

    def worker():
        while True:
            with lock:
                task = next(order, None)
            if task is None:
                return
            j, b = task
            try:
                if b > 0:
                    done[j][b - 1].wait()
                if not errors:
                    results[j][b] = jobs[j](*blocks[b])
            except BaseException as exc:
                errors.append(exc)
            finally:
                done[j][b].set()

    futures = [executor.submit(worker) for _ in range(threads)]
    for f in futures:
        f.result()
    if errors:
        raise errors[0]
    return results
