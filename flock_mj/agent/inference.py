"""Batch-invariant float64 inference of the trained actors: each row's action is computed by the
same scalar-order arithmetic, whatever the other rows and however many share the call.

Why not BLAS: a GEMM picks its kernel by the matrix shape and the CPU (MKL and OpenBLAS each have
AVX2, AVX-512 and small-matrix paths), and each kernel sums a dot product in its own order, so
one UAV's action in a batch of B·K rows and in a flock of K rows can differ in the last bit. A
closed-loop episode amplifies that bit into a different trajectory, so "batched evaluation equals
single-environment evaluation, episode for episode" cannot rest on BLAS. Here every output
element is `b[j] + x[0] w[0, j] + x[1] w[1, j] + ...`, accumulated left to right in float64 (zero
inputs, which ReLU makes common, are skipped: adding 0 * w changes nothing but a zero's sign).
The loops are compiled once by numba (no fast-math: no reassociation) and run one row at a time.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

RELU, TANH, LINEAR = 0, 1, 2
"""Activation codes of `Dense.activation`."""


class Dense(NamedTuple):
    """One affine layer `act(x W + b)` in float64."""

    weight: np.ndarray
    """(I, O) float64, the transpose of torch.nn.Linear's weight."""
    bias: np.ndarray
    """(O,) float64."""
    activation: int
    """RELU, TANH or LINEAR."""


BLOCK = 4
"""Rows that share one pass over the weights (each still summed on its own, in the same order)."""


@numba.njit(cache=True, nogil=True)
def _dense(x: np.ndarray, w: np.ndarray, b: np.ndarray, activation: int) -> np.ndarray:
    n, d_in = x.shape
    d_out = w.shape[1]
    out = np.empty((n, d_out))
    acc = np.empty((BLOCK, d_out))
    for r0 in range(0, n, BLOCK):
        rows = min(BLOCK, n - r0)
        for i in range(rows):
            for j in range(d_out):
                acc[i, j] = b[j]
        for k in range(d_in):
            for i in range(rows):
                xk = x[r0 + i, k]
                if xk != 0.0:
                    for j in range(d_out):
                        acc[i, j] += xk * w[k, j]
        for i in range(rows):
            for j in range(d_out):
                v = acc[i, j]
                if activation == 0:
                    v = v if v > 0.0 else 0.0
                elif activation == 1:
                    v = np.tanh(v)
                out[r0 + i, j] = v
    return out


@numba.njit(cache=True, nogil=True)
def _masked_mean(encoded: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, k, E) slot encodings, (N, k) masks -> (N, E): the sum over filled slots in slot order,
    divided by max(number filled, 1)."""
    n, k, e = encoded.shape
    out = np.zeros((n, e))
    for r in range(n):
        count = 0.0
        for s in range(k):
            m = mask[r, s]
            count += m
            if m != 0.0:
                for j in range(e):
                    out[r, j] += encoded[r, s, j] * m
        count = count if count > 1.0 else 1.0
        for j in range(e):
            out[r, j] /= count
    return out


@numba.njit(cache=True, nogil=True)
def _attention(query: np.ndarray, keys: np.ndarray, values: np.ndarray, mask: np.ndarray,
               heads: int) -> np.ndarray:
    """(N, E) queries, (N, k, E) keys and values, (N, k) masks -> (N, E): per head, the softmax
    of query . key / sqrt(E / heads) over the filled slots (in slot order, the largest score
    subtracted first) weighting the values; zeros for a row with no filled slot."""
    n, k, e = keys.shape
    d = e // heads
    scale = 1.0 / np.sqrt(d)
    out = np.zeros((n, e))
    scores = np.empty(k)
    for r in range(n):
        for h in range(heads):
            lo = h * d
            best = -np.inf
            for s in range(k):
                if mask[r, s] > 0.5:
                    acc = 0.0
                    for j in range(d):
                        acc += query[r, lo + j] * keys[r, s, lo + j]
                    scores[s] = acc * scale
                    best = max(best, scores[s])
            if best == -np.inf:
                continue
            total = 0.0
            for s in range(k):
                if mask[r, s] > 0.5:
                    scores[s] = np.exp(scores[s] - best)
                    total += scores[s]
            for s in range(k):
                if mask[r, s] > 0.5:
                    w = scores[s] / total
                    for j in range(d):
                        out[r, lo + j] += w * values[r, s, lo + j]
    return out


def attention(query: np.ndarray, keys: np.ndarray, values: np.ndarray, mask: np.ndarray,
              heads: int) -> np.ndarray:
    """The attention pooling of `agent.swarm.AttentionEncoder` in row-invariant float64."""
    c = np.ascontiguousarray
    return _attention(c(query, dtype=np.float64), c(keys, dtype=np.float64),
                      c(values, dtype=np.float64), c(mask, dtype=np.float64), int(heads))


def mlp(layers: tuple[Dense, ...], x: np.ndarray) -> np.ndarray:
    """(N, I) inputs through `layers` in order, row by row -> (N, O) float64."""
    out = np.ascontiguousarray(x, dtype=np.float64)
    for layer in layers:
        out = _dense(out, layer.weight, layer.bias, layer.activation)
    return out


def masked_mean(encoded: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The deep-sets pooling of `agent.swarm.SetEncoder` in row-invariant float64."""
    return _masked_mean(np.ascontiguousarray(encoded, dtype=np.float64),
                        np.ascontiguousarray(mask, dtype=np.float64))
