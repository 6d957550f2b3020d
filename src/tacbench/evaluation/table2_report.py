"""Table 2's Markdown, generated from the committed cell files (``tacbench table2 report``):
the table with the paper's column, the touch ablation, the touch inputs, per-seed rates, the
training-seed spread and the ball-sorting partial credit; ``update_docs`` fills (or checks) the
generated blocks of README.md and benchmarks/RESULTS.md. The queue that makes the files is
:mod:`tacbench.evaluation.table2`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tacbench._protocol import fisher_exact, wilson_interval
from tacbench.evaluation.docblocks import fill_blocks
from tacbench.evaluation.table2 import (
    ARCHS,
    DEFAULT_TOUCH,
    EVAL_PROTOCOL,
    NOTOUCH,
    PAPER_TABLE2,
    TASKS,
    TOUCH_INPUTS,
    read_json,
)


def load_cells(results: str | Path) -> dict[tuple[str, str], dict[str, Any]]:
    """{(task, cell name): evaluation} from RESULTS/<task>/<cell>/eval.json."""
    root = Path(results)
    if not root.is_dir():
        raise ValueError(f"results folder {results} does not exist")
    out = {}
    for f in sorted(root.glob("*/*/eval.json")):
        data = read_json(f)
        if data is None or not str(data.get("protocol", "")).startswith("tacbench-eval-"):
            raise ValueError(f"{f} is not an evaluation results file")
        out[f.parent.parent.name, f.parent.name] = data
    return out


def _pooled(r: dict[str, Any], key: str = "success_at_end") -> tuple[int, int]:
    s = r[key]
    if "pooled" in s:
        return int(s["pooled"]["successes"]), int(s["pooled"]["episodes"])
    n = int(r["episodes_per_seed"]) * int(r["seeds"])
    return int(round(sum(s["per_seed"]) * r["episodes_per_seed"])), n


def _fraction(r: dict[str, Any]) -> float:
    k, n = _pooled(r)
    return k / n


def _rate(r: dict[str, Any] | None) -> str:
    """``rate [Wilson 95%]`` in percent, from the pooled episodes."""
    if r is None:
        return "–"
    k, n = _pooled(r)
    lo, hi = wilson_interval(k, n)
    tag = "" if r.get("protocol") == EVAL_PROTOCOL else " (v1)"
    return f"{100 * k / n:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]{tag}"


def _seeds(r: dict[str, Any]) -> str:
    s = r["success_at_end"]
    per = " / ".join(f"{100 * x:.0f}" for x in s["per_seed"])
    ci = s.get("ci95")
    return per + (f" (t: [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}])" if ci else "")


def _machine(r: dict[str, Any]) -> str:
    m = r.get("machine") or {}
    return f"{m.get('cpu', '?')} (family {m.get('cpu_family', '?')})"


def report(results: str | Path = "benchmarks/results/table2") -> str:
    """The Markdown of Table 2 and its companions from the committed cell files: (1) the recipe's
    cells (touch input ``DEFAULT_TOUCH``) per architecture with the paper's figure; (2) the touch
    ablation per architecture (pooled counts, two-sided Fisher exact test); (3) the other touch
    inputs where measured; (4) per-seed rates with the t-interval over seeds; (5) tasks with
    partial credit (ball sorting: the fraction of balls in the correct bin)."""
    every = load_cells(results)
    cells = {k: v for k, v in every.items() if "_seed" not in k[1]}
    tasks = [t for t in TASKS if any(k[0] == t for k in every)]
    tasks += sorted({t for t, _ in every} - set(tasks))
    archs = [a for a in ARCHS if any(k[1].startswith(a + "_") for k in cells)]
    get = lambda t, a, i: cells.get((t, f"{a}_{i}"))
    n = sorted({(r["seeds"], r["episodes_per_seed"]) for r in cells.values()})
    md = [f"Success at episode end, % over all episodes pooled [Wilson 95% interval] "
          f"({', '.join(f'{s} seeds x {e} episodes' for s, e in n)}; protocol {EVAL_PROTOCOL} unless marked). "
          f"Ours: the CPU recipe (visible state + proprioception + touch `{DEFAULT_TOUCH}` from FlexiTac, no "
          "camera; `cpu` preset). Paper: 224x224 RGB + tactile images, so not the same experiment.", "",
          "| task | " + " | ".join(f"{a} | paper" for a in archs) + " |",
          "|---|" + "---|---|" * len(archs)]
    for t in tasks:
        row = []
        for a in archs:
            paper = PAPER_TABLE2.get(t, {}).get(a)
            row += [_rate(get(t, a, DEFAULT_TOUCH)), "–" if paper is None else f"{100 * paper:.0f}"]
        md.append(f"| {t} | " + " | ".join(row) + " |")

    md += ["", "Touch ablation: with touch against `--modalities proprio` (state + proprioception), pooled "
           "successes, two-sided Fisher exact test.", "",
           "| task | architecture | touch | no touch | gap, points | Fisher p |", "|---|---|---|---|---|---|"]
    for t in tasks:
        for a in archs:
            on, off = get(t, a, DEFAULT_TOUCH), get(t, a, NOTOUCH)
            if on is None or off is None:
                continue
            (k1, n1), (k2, n2) = _pooled(on), _pooled(off)
            p = fisher_exact(k1, n1, k2, n2)
            md.append(f"| {t} | {a} | {k1}/{n1} | {k2}/{n2} | {100 * (k1 / n1 - k2 / n2):+.1f} | "
                      f"{'**' if p < 0.05 else ''}{p:.3g}{'**' if p < 0.05 else ''} |")

    others = [i for i in TOUCH_INPUTS if i != DEFAULT_TOUCH and any(k[1].endswith("_" + i) for k in cells)]
    if others:
        ins = [DEFAULT_TOUCH, *others, NOTOUCH]
        md += ["", "Touch inputs (the recipe's choice): success, % [Wilson 95%], per input.", "",
               "| task | architecture | " + " | ".join(ins) + " |", "|---|---|" + "---|" * len(ins)]
        for t in tasks:
            for a in archs:
                if not any(get(t, a, i) for i in others):
                    continue
                md.append(f"| {t} | {a} | " + " | ".join(_rate(get(t, a, i)) for i in ins) + " |")

    md += ["", "Per seed: success at end per evaluation seed, % (t-interval over seeds); training steps/s "
           "(last session) and the CPU it ran on.", "",
           "| task | cell | per seed | success ever, % | steps/s | CPU |", "|---|---|---|---|---|---|"]
    for (t, name), r in sorted(every.items(), key=lambda kv: (tasks.index(kv[0][0]), kv[0][1])):
        k, n_ = _pooled(r, "success_ever")
        md.append(f"| {t} | {name} | {_seeds(r)} | {100 * k / n_:.1f} | {_steps_per_s(Path(results) / t / name)} | "
                  f"{_machine(r)} |")

    spread = sorted({(t, name.split("_seed")[0]) for t, name in every if "_seed" in name})
    if spread:
        md += ["", "Training-seed spread: the same cell trained with other seeds (weights, batch order, noise), "
               "evaluated on the same frozen episodes.", "",
               "| task | cell | success per training seed, % (seed: pooled) | spread, points |", "|---|---|---|---|"]
        for t, base in spread:
            runs = sorted(((0, cells.get((t, base))), *((int(n.split("_seed")[1]), r) for (tt, n), r in every.items()
                                                         if tt == t and n.startswith(base + "_seed"))),
                          key=lambda kr: kr[0])
            rates = [(k, _fraction(r)) for k, r in runs if r is not None]
            md.append(f"| {t} | {base} | " + ", ".join(f"{k}: {100 * f:.1f}" for k, f in rates) +
                      f" | {100 * (max(f for _, f in rates) - min(f for _, f in rates)):.1f} |")

    partial = [(key, r) for key, r in sorted(every.items()) if any("n_sorted" in ep.get("final_info", {})
                                                                   for ep in r.get("episodes", []))]
    if partial:
        md += ["", "Partial credit (ball_classification): balls in the correct bin at the episode's end, % of all "
               "balls.", "", "| task | cell | balls sorted, % | episodes with 0 / 1 / 2 sorted |", "|---|---|---|---|"]
        for (t, name), r in partial:
            counts = [ep.get("final_info", {}).get("n_sorted", 0) for ep in r["episodes"]]
            hist = " / ".join(str(counts.count(v)) for v in (0, 1, 2))
            md.append(f"| {t} | {name} | {100 * sum(counts) / (2 * len(counts)):.1f} | {hist} |")
    return "\n".join(md) + "\n"


def _rate_value(cell_dir: Path) -> float:
    """Training steps/s of the cell's last session (0 where not recorded)."""
    try:
        lines = (cell_dir / "sessions.jsonl").read_text().splitlines()
        rate = json.loads(lines[-1]).get("steps_per_s")
    except (OSError, IndexError, json.JSONDecodeError):
        return 0.0
    return float(rate or 0.0)


def _steps_per_s(cell_dir: Path) -> str:
    rate = _rate_value(cell_dir)
    return f"{rate:.1f}" if rate else "–"


def summary(results: str | Path = "benchmarks/results/table2") -> str:
    """The README's summary: per task, the best architecture with touch (recipe input) and the
    same architecture without touch, pooled, from the committed files."""
    cells = load_cells(results)
    lines = []
    for t in [t for t in TASKS if any(k[0] == t for k in cells)]:
        best = max((a for a in ARCHS if (t, f"{a}_{DEFAULT_TOUCH}") in cells),
                   key=lambda a: _fraction(cells[t, f"{a}_{DEFAULT_TOUCH}"]), default=None)
        if best is None:
            continue
        off = cells.get((t, f"{best}_{NOTOUCH}"))
        paper = max(PAPER_TABLE2.get(t, {}).values(), default=None)
        lines.append(f"- {t}: {best} {_rate(cells[t, f'{best}_{DEFAULT_TOUCH}'])} with touch"
                     + (f", {_rate(off)} without" if off else "")
                     + (f" (paper's best: {100 * paper:.0f})" if paper is not None else ""))
    n_tasks = len({t for t, _ in cells})
    head = f"{len(cells)} cells on {n_tasks} tasks so far (success %, pooled [Wilson 95%]):"
    return "\n".join([head, *lines]) + "\n"


def touch_choice(results: str | Path = "benchmarks/results/table2") -> dict[str, Any] | None:
    """The recipe's touch input, chosen from the committed cells: over the (task, architecture)
    pairs where every measured touch input and ``notouch`` have a cell, the input with the most
    pooled successes in total (ties: the faster training, mean steps/s over those cells).
    Returns the totals and the choice, or None where no pair has two touch inputs measured."""
    cells = {k: v for k, v in load_cells(results).items() if "_seed" not in k[1]}
    pairs = sorted({(t, a) for t, n in cells for a in ARCHS if n.startswith(a + "_")})
    measured = [i for i in TOUCH_INPUTS if any((t, f"{a}_{i}") in cells for t, a in pairs)]
    ins = [*measured, NOTOUCH]
    full = [(t, a) for t, a in pairs if all((t, f"{a}_{i}") in cells for i in ins)]
    if len(measured) < 2 or not full:
        return None
    totals, rates = {}, {}
    for i in ins:
        got = [_pooled(cells[t, f"{a}_{i}"]) for t, a in full]
        totals[i] = (sum(k for k, _ in got), sum(n for _, n in got))
        rates[i] = sum(_rate_value(Path(results) / t / f"{a}_{i}") for t, a in full) / len(full)
    best = max(measured, key=lambda i: (totals[i][0], rates[i]))
    second = max((i for i in measured if i != best), key=lambda i: totals[i][0])
    (k1, n1), (k2, n2) = totals[best], totals[second]
    return {"pairs": full, "totals": totals, "steps_per_s": rates, "choice": best, "runner_up": second,
            "fisher_p": fisher_exact(k1, n1, k2, n2)}


def touch_block(results: str | Path = "benchmarks/results/table2") -> str:
    """The RESULTS.md paragraph of :func:`touch_choice` (what the recipe's input rests on)."""
    c = touch_choice(results)
    if c is None:
        return "No task has two touch inputs measured yet.\n"
    where = ", ".join(f"{t} ({a})" for t, a in c["pairs"])
    rows = [f"| {i} | {k}/{n} | {100 * k / n:.1f} | {c['steps_per_s'][i]:.1f} |" for i, (k, n) in c["totals"].items()]
    agree = ("the recipe uses it" if c["choice"] == DEFAULT_TOUCH else
             f"**the recipe's DEFAULT_TOUCH is `{DEFAULT_TOUCH}`: it disagrees, change it**")
    return "\n".join([f"Pooled over {where}: successes per input, and the mean training steps/s of those "
                      "cells (last session of each).", "", "| input | successes | % | training steps/s |",
                      "|---|---|---|---|", *rows, "",
                      f"Most successes: `{c['choice']}` ({agree}); against the runner-up `{c['runner_up']}`, "
                      f"two-sided Fisher p = {c['fisher_p']:.3g} "
                      f"({'' if c['fisher_p'] < 0.05 else 'not '}significant at 0.05)."]) + "\n"


BLOCKS = {"table2": report, "table2-summary": summary, "touch-input": touch_block}  # marker -> what fills it


def update_docs(results: str | Path, files: list[str | Path], check: bool = False) -> list[str]:
    """Fill (or, with ``check``, verify) the generated blocks of ``files`` named in :data:`BLOCKS`
    (``table2``: :func:`report`; ``table2-summary``: :func:`summary`; ``touch-input``:
    :func:`touch_block`) from the cell files in ``results`` (:func:`docblocks.fill_blocks`)."""
    made = {name: fn(results) for name, fn in BLOCKS.items()}
    return fill_blocks(files, made, f"tacbench table2 report --results {results}", check)
