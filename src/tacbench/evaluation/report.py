"""Evaluation results -> the paper's Table 2: ``report(paths) -> (markdown, csv)``.

Rows are tasks grouped by category (``TASK_CATEGORIES``; unregistered names go under
``other``), columns are architectures (the results' ``label``: the policy name plus its
ablation switches), cells are the success-at-end rate over seeds as ``mean ± std`` in percent.
A task evaluated with several sensors gets one row per sensor (``task / sensor``).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tacbench.evaluation.policy_eval import PROTOCOL

TASK_CATEGORIES: dict[str, list[str]] = {
    "occlusion": ["blind_insertion"],
    "force-critical": ["stack_cube", "peg_insertion", "usb_insertion", "plug_insertion"],
    "in-hand": [],
}
OTHER = "other"
ARCH_ORDER = ("transformer", "early_fusion", "cp", "cma")
MISSING = "–"


def category_of(task: str) -> str:
    for cat, tasks in TASK_CATEGORIES.items():
        if task in tasks:
            return cat
    return OTHER


def _files(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    if isinstance(paths, (str, Path)):
        paths = [paths]
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(p.rglob("*.json"))
        elif p.is_file():
            files.append(p)
        else:
            raise ValueError(f"results path {p} does not exist")
    return files


def load_results(paths: str | Path | Iterable[str | Path]) -> list[dict[str, Any]]:
    """Evaluation results from JSON files and directories (searched recursively; JSON files
    that are not evaluation results are skipped in directories, refused when named)."""
    given = {Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)}
    out = []
    for f in _files(paths):
        try:
            data = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as err:
            if f in given:
                raise ValueError(f"{f} is not a readable results JSON: {err}") from None
            continue
        if not isinstance(data, dict) or data.get("protocol") != PROTOCOL:
            if f in given:
                raise ValueError(f"{f} is not a {PROTOCOL} evaluation results file")
            continue
        data["_path"] = str(f)
        out.append(data)
    if not out:
        raise ValueError(f"no evaluation results found in {', '.join(map(str, sorted(given)))}")
    return out


def _arch_key(label: str) -> tuple[int, str]:
    base = label.split(" (")[0]
    return (ARCH_ORDER.index(base) if base in ARCH_ORDER else len(ARCH_ORDER), label)


def table(results: list[dict[str, Any]]) -> tuple[list[tuple[str, str]], list[str], dict]:
    """(rows as (category, row name) in order, architecture columns, {(row, arch): result})."""
    multi_sensor = {t for t in {r["task"] for r in results}
                    if len({r["sensor"] for r in results if r["task"] == t}) > 1}
    cells: dict[tuple[str, str], dict[str, Any]] = {}
    rows: dict[str, tuple[str, str]] = {}
    for r in results:
        name = f"{r['task']} / {r['sensor']}" if r["task"] in multi_sensor else r["task"]
        arch = r.get("label") or r["policy"]
        if (name, arch) in cells:
            raise ValueError(f"two results for {arch} on {name}: {cells[name, arch]['_path']} and {r['_path']}")
        cells[name, arch] = r
        rows[name] = (category_of(r["task"]), r["task"])
    cats = [*TASK_CATEGORIES, OTHER]

    def row_key(name: str):
        cat, task = rows[name]
        order = TASK_CATEGORIES.get(cat, [])
        return (cats.index(cat), order.index(task) if task in order else len(order), name)

    ordered = [(rows[n][0], n) for n in sorted(rows, key=row_key)]
    archs = sorted({a for _, a in cells}, key=_arch_key)
    return ordered, archs, cells


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return MISSING
    s = r["success_at_end"]
    return f"{100 * s['mean']:.1f} ± {100 * s['std']:.1f}"


def report(paths: str | Path | Iterable[str | Path]) -> tuple[str, str]:
    """(Markdown, CSV) of the results in ``paths`` (files and/or directories) in the Table 2
    layout: success-at-end mean ± std over seeds, percent."""
    results = load_results(paths)
    rows, archs, cells = table(results)
    n_seeds = sorted({r["seeds"] for r in results})
    n_eps = sorted({r["episodes_per_seed"] for r in results})
    caption = ("Success rate at episode end, % (mean ± std over "
               f"{'/'.join(map(str, n_seeds))} seeds x {'/'.join(map(str, n_eps))} episodes; {PROTOCOL}).")
    md = [caption, "",
          "| task | " + " | ".join(archs) + " |", "|---|" + "---|" * len(archs)]
    current = None
    for cat, name in rows:
        if cat != current:
            md.append(f"| **{cat}** |" + " |" * len(archs))
            current = cat
        md.append(f"| {name} | " + " | ".join(_cell(cells.get((name, a))) for a in archs) + " |")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["category", "task"] + [f"{a} {stat}" for a in archs for stat in ("mean", "std")])
    for cat, name in rows:
        vals = []
        for a in archs:
            r = cells.get((name, a))
            vals += ["", ""] if r is None else [f"{100 * r['success_at_end']['mean']:.2f}",
                                                f"{100 * r['success_at_end']['std']:.2f}"]
        w.writerow([cat, name] + vals)
    return "\n".join(md) + "\n", buf.getvalue()
