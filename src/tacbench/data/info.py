"""`tacbench dataset info`: what an episode store holds."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench.data.store import EpisodeStore


@dataclass(frozen=True)
class InfoConfig:
    """Attributes:
        path: the episode store directory.
        verify: read every episode and check its checksums (slow for big stores); without it
            the summary says ``verified: false`` (the layout and metadata were checked, not the
            frames).
    """

    path: str = ""
    verify: bool = False


def _dir_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def run(cfg: InfoConfig) -> dict[str, Any]:
    """Summary of a store: episodes, frames, keys (shape, dtype, bytes on disk), success rate,
    metadata, and whether the collection finished."""
    store = EpisodeStore.open(cfg.path)
    attempts = store.attempts()
    stored = [r for r in attempts if r.stored]
    frames = sum(r.length for r in stored)
    key_bytes = {k: 0 for k in store.features}
    for r in stored:
        for k in store.features:
            key_bytes[k] += _dir_bytes(r.path / "data" / k)
    n_success = sum(r.success for r in attempts)
    keys = {
        k: {"shape": f["shape"], "dtype": f["dtype"], "bytes": key_bytes[k],
            "bytes_per_frame": key_bytes[k] / frames if frames else 0.0}
        for k, f in store.features.items()
    }
    total = sum(key_bytes.values())
    out = {
        "path": str(store.root),
        "task": store.task,
        "sensor": store.sensor,
        "complete": store.complete,
        "episodes": len(stored),
        "successful_episodes": sum(r.success for r in stored),
        "frames": frames,
        "attempts": len(attempts),
        "success_rate": n_success / len(attempts) if attempts else 0.0,
        "mean_length": frames / len(stored) if stored else 0.0,
        "fps": store.fps,
        "keys": keys,
        "bytes": total,
        "bytes_per_frame": total / frames if frames else 0.0,
        "base_seed": store.meta.get("base_seed"),
        "expert": store.meta.get("expert"),
        "tacbench_version": store.meta.get("tacbench_version"),
        "created_utc": store.meta.get("created_utc"),
    }
    out["verified"] = bool(cfg.verify)
    if cfg.verify:
        bad = store.damaged()
        out["verified_episodes"] = len(stored)
        out["damaged_episodes"] = {str(a): msg for a, msg in bad.items()}
    return out


def format_info(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`run`'s result."""
    lines = [
        f"{info['path']}: task {info['task']}, sensor {info['sensor']}"
        + ("" if info["complete"] else "  [PARTIAL: collection not finished]"),
        f"  episodes {info['episodes']} ({info['successful_episodes']} successful), frames {info['frames']}, "
        f"mean length {info['mean_length']:.1f}, {info['fps']:g} Hz",
        f"  attempts {info['attempts']}, expert success rate {info['success_rate']:.1%}",
        f"  size {info['bytes'] / 1e6:.1f} MB ({info['bytes_per_frame'] / 1e3:.1f} kB/frame)",
        f"  {'key':16s} {'shape':18s} {'dtype':8s} {'MB':>9s} {'kB/frame':>9s}",
    ]
    for k, v in info["keys"].items():
        lines.append(f"  {k:16s} {str(tuple(v['shape'])):18s} {v['dtype']:8s} {v['bytes'] / 1e6:9.2f} "
                     f"{v['bytes_per_frame'] / 1e3:9.2f}")
    if not info["verified"]:
        lines.append("  checksums not verified (layout and metadata only; --verify reads every frame)")
    elif info["damaged_episodes"]:
        lines.append(f"  DAMAGED: {len(info['damaged_episodes'])} of {info['verified_episodes']} episodes fail their "
                     f"checksums (attempts {', '.join(info['damaged_episodes'])}); repair: tacbench dataset repair "
                     f"{info['path']}")
        lines += [f"    {msg}" for msg in list(info["damaged_episodes"].values())[:5]]
    else:
        lines.append(f"  verified {info['verified_episodes']} episodes against their checksums: OK")
    return "\n".join(lines)
