"""Input generators shared by the fuzz tests: random bytes and mutations of valid inputs.

Seeded (``numpy.random.Generator``), so a failing input is reproducible from the test's
seed and index. Mutations: bit flips, interesting byte values, truncation, extension,
insertion, deletion, chunk duplication and splicing of two valid inputs.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

_INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF, 0xC0, 0xDB, 0xDC, 0xDD, 0xAA, 0x44, 0x12)


def random_bytes(rng: np.random.Generator, max_len: int) -> bytes:
    return rng.bytes(int(rng.integers(0, max_len + 1)))


def mutate(rng: np.random.Generator, data: bytes, pool: Sequence[bytes]) -> bytes:
    """One to four random mutations of ``data``."""
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(8))
        if op == 0 and b:  # bit flip
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
        elif op == 1 and b:  # interesting byte
            b[int(rng.integers(len(b)))] = _INTERESTING[int(rng.integers(len(_INTERESTING)))]
        elif op == 2 and b:  # truncate
            del b[int(rng.integers(len(b))):]
        elif op == 3:  # extend
            b += rng.bytes(int(rng.integers(1, 16)))
        elif op == 4:  # insert a byte
            b.insert(int(rng.integers(len(b) + 1)), int(rng.integers(256)))
        elif op == 5 and b:  # delete a byte
            del b[int(rng.integers(len(b)))]
        elif op == 6 and b:  # duplicate a chunk
            i = int(rng.integers(len(b)))
            j = int(rng.integers(i, len(b) + 1))
            b[j:j] = b[i:j]
        elif op == 7 and pool:  # splice with another valid input
            other = pool[int(rng.integers(len(pool)))]
            cut = int(rng.integers(len(b) + 1))
            b = b[:cut] + other[int(rng.integers(len(other) + 1)):]
    return bytes(b)


def inputs(rng: np.random.Generator, pool: Sequence[bytes], n: int,
           max_len: int = 96) -> Iterator[bytes]:
    """``n`` inputs: a quarter random bytes, the rest mutations of the valid ``pool``."""
    for _ in range(n):
        if not pool or rng.random() < 0.25:
            yield random_bytes(rng, max_len)
        else:
            yield mutate(rng, pool[int(rng.integers(len(pool)))], pool)
