"""Standalone repro of the oneDNN heap corruption behind tacbench._torch.dense (torch only).

The weight gradient of a 1x1, stride-2 Conv2d on channels-last input with fewer than 8 input
channels, on one thread, runs oneDNN's ``jit_avx2_1x1_convolution_bwd_weights_t`` on CPUs
without AVX-512 (seen on an AMD EPYC, torch 2.13.0+cpu, oneDNN v3.12.0), which writes out of
bounds: glibc aborts (exit -6) or the process segfaults (-11). Each case runs in its own child
process::

    python benchmarks/investigations/onednn_1x1_repro.py                 # table of exit codes
    python benchmarks/investigations/onednn_1x1_repro.py --case nhwc 4   # one case in this process
    valgrind python benchmarks/investigations/onednn_1x1_repro.py --case nhwc 4   # "Invalid write" in the kernel
    ONEDNN_VERBOSE=1 python benchmarks/investigations/onednn_1x1_repro.py --case nhwc 4   # the kernel's name
"""

from __future__ import annotations

import argparse
import subprocess
import sys


def case(layout: str, channels: int, stride: int = 2, iters: int = 50) -> None:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(0)
    x = torch.rand(8, channels, 16, 16)
    if layout == "nhwc":
        x = x.contiguous(memory_format=torch.channels_last)
    conv = torch.nn.Conv2d(channels, 2 * channels, 1, stride, bias=False)
    for _ in range(iters):
        conv(x).square().mean().backward()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", nargs=2, metavar=("LAYOUT", "CHANNELS"), help="run one case here")
    p.add_argument("--stride", type=int, default=2)
    args = p.parse_args()
    if args.case:
        case(args.case[0], int(args.case[1]), args.stride)
        print("ok")
        return
    import torch

    print(f"torch {torch.__version__}, {torch.backends.cpu.get_cpu_capability()}")
    print("exit code of a child process per case (0 = fine, -6 = glibc abort, -11 = segfault)")
    print("channels | " + " | ".join(f"{lay} s{s}" for lay in ("nhwc", "nchw") for s in (1, 2)))
    for c in (1, 2, 3, 4, 6, 7, 8, 12, 16):
        codes = []
        for lay in ("nhwc", "nchw"):
            for s in (1, 2):
                r = subprocess.run([sys.executable, __file__, "--case", lay, str(c), "--stride", str(s)],
                                   capture_output=True, text=True, timeout=120)
                codes.append(str(r.returncode))
        print(f"{c:8d} | " + " | ".join(codes), flush=True)


if __name__ == "__main__":
    main()
