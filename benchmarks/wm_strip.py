"""A PNG strip of a world model's prediction video (``tacbench wm eval`` writes them next to its
results: real frames on top, imagined below, camera and tactile side by side), for Markdown.

    python benchmarks/wm_strip.py VIDEO.mp4 OUT.png [--frames 0,5,10,15] [--scale 0.5]
"""

from __future__ import annotations

import argparse

import imageio.v2 as imageio
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("video")
    parser.add_argument("out")
    parser.add_argument("--frames", default="0,5,10,15", help="frame indices, comma-separated")
    parser.add_argument("--scale", type=float, default=0.5, help="downscale factor (nearest)")
    args = parser.parse_args()
    frames = imageio.mimread(args.video, memtest=False)
    picks = [int(i) for i in args.frames.split(",")]
    if max(picks) >= len(frames):
        raise SystemExit(f"{args.video} has {len(frames)} frames; asked for {max(picks)}")
    step = max(1, round(1 / args.scale))
    tiles = [np.asarray(frames[i])[::step, ::step, :3] for i in picks]
    gap = np.full((tiles[0].shape[0], 4, 3), 255, np.uint8)
    strip = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
    imageio.imwrite(args.out, strip)
    print(f"{args.out}: frames {picks} of {len(frames)}, {strip.shape[1]}x{strip.shape[0]}")


if __name__ == "__main__":
    main()
