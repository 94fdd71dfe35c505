"""Compiled (numba) greedy action of a small MLP for one step of a rollout (text section 5).

DQN acts by ``argmax_a Q(s, a; theta)``, one observation per environment per step. For
an MLP on a handful of rows, numpy's cost is its calls (eight of them for two
hidden layers) rather than its arithmetic; this kernel does the same
products, biases, activations and argmax in one call. It reads the layers from one
float32 vector (:func:`markovrl.deep.fast.host.pack_layers` writes it: each layer's kernel,
row-major, then its bias) and the widths ``[in, h_1, ..., out]``. A zero input to a
layer (ReLU's) adds nothing to the sum, so its row of the kernel is skipped; the sums
are otherwise taken in the order a product row-by-row would, in float32 without
reassociation. Ties go to the first action, as with ``np.argmax``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, boundscheck=False)
def _affine(a, kernel, bias, out, din, dout):  # type: ignore[no-untyped-def]
    for j in range(dout):
        out[j] = bias[j]
    for i in range(din):
        ai = a[i]
        if ai != 0.0:
            for j in range(dout):
                out[j] += ai * kernel[i, j]


@njit(cache=True, boundscheck=False)
def mlp_argmax(x, flat, dims, relu):  # type: ignore[no-untyped-def]
    """``argmax`` over the last layer of ``x`` (rows) through the packed layers.

    ``relu`` (else tanh) follows every layer but the last.
    """
    n = x.shape[0]
    n_layers = dims.shape[0] - 1
    width = 0
    for k in range(n_layers + 1):
        width = max(width, dims[k])
    bufs = np.empty((2, width), np.float32)
    out = np.empty(n, np.int64)
    for r in range(n):
        cur = 0
        for i in range(dims[0]):
            bufs[0, i] = x[r, i]
        off = 0
        for layer in range(n_layers):
            din = dims[layer]
            dout = dims[layer + 1]
            kernel = flat[off : off + din * dout].reshape((din, dout))
            bias = flat[off + din * dout : off + din * dout + dout]
            off += din * dout + dout
            h = bufs[1 - cur]
            _affine(bufs[cur], kernel, bias, h, din, dout)
            if layer < n_layers - 1:
                if relu:
                    for j in range(dout):
                        if h[j] < 0.0:
                            h[j] = 0.0
                else:
                    for j in range(dout):
                        h[j] = np.tanh(h[j])
            cur = 1 - cur
        q = bufs[cur]
        best = 0
        for j in range(1, dims[n_layers]):
            if q[j] > q[best]:
                best = j
        out[r] = best
    return out
