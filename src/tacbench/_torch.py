"""Torch helpers shared by the learning layers (data, policies, world models).

``dense(x)``: the memory layout every convolution input must have (PyTorch's default
contiguous NCHW / NCL).

Why (measured on an AMD EPYC with AVX2 and no AVX-512, torch 2.13.0+cpu, oneDNN v3.12.0):
oneDNN's ``jit_avx2_1x1_convolution_bwd_weights_t`` writes past its buffer when it computes the
weight gradient of a 1x1, stride-2 convolution with fewer than 8 input channels on
channels-last (NHWC, oneDNN ``acdb``) input with one thread: glibc then aborts with ``free():
invalid next size`` or ``corrupted size vs. prev_size``, or the process segfaults (valgrind:
"Invalid write of size 8" inside that kernel). A tensor made by ``permute(0, 3, 1, 2)`` of an
(N, H, W, C) image *is* channels-last in memory, so PyTorch picks the NHWC kernel for it. On
NCHW input oneDNN reorders to a padded blocked layout first and the same kernel is safe.
Training on NCHW input is also 1.03-1.49x faster than on NHWC for our policies on that CPU,
and 2.0-3.0x faster than with oneDNN disabled (``bench_policies.py --compare-layouts``,
benchmarks/RESULTS.md, "oneDNN heap corruption"); the standalone repro is
``benchmarks/investigations/onednn_1x1_repro.py``.
"""

from __future__ import annotations

import torch


def dense(x: torch.Tensor) -> torch.Tensor:
    """``x`` in contiguous (NCHW) layout: a no-op for contiguous tensors, a copy otherwise
    (channels-last inputs are converted; see the module docstring for why this matters)."""
    return x.contiguous()
