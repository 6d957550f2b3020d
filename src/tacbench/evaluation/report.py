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

from tacbench.evaluation.policy_eval import PROTOCOL, PROTOCOLS
from tacbench.worldmodels.protocol import PROTOCOL as WM_PROTOCOL

_KNOWN = (*PROTOCOLS, WM_PROTOCOL)
WM_ORDER = ("visual_only", "vt_concat", "vt_crossattn")

TASK_CATEGORIES: dict[str, list[str]] = {
    "occlusion": ["blind_insertion", "object_search"],
    "force-critical": ["stack_cube", "peg_insertion", "usb_insertion", "plug_insertion", "screw_nut_bolt",
                       "gears_assembly", "bulb_assembly", "ball_classification", "sliding_door_open",
                       "pulling_door_open", "hinge_door_open"],
    "in-hand": ["test_tube_arrangement"],
    "bimanual": ["bimanual_handover"],  # not in the paper: the ALOHA platform's task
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


def load_results(paths: str | Path | Iterable[str | Path], protocols: tuple[str, ...] = PROTOCOLS,
                 strict: bool = True) -> list[dict[str, Any]]:
    """Results of ``protocols`` from JSON files and directories (searched recursively; other
    JSON files are skipped in directories and, with ``strict``, refused when named)."""
    given = {Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)}
    out = []
    for f in _files(paths):
        try:
            data = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as err:
            if f in given:
                raise ValueError(f"{f} is not a readable results JSON: {err}") from None
            continue
        if not isinstance(data, dict) or data.get("protocol") not in protocols:
            if f in given and strict and not (isinstance(data, dict) and data.get("protocol") in _KNOWN):
                raise ValueError(f"{f} is not a {' or '.join(protocols)} results file")
            continue
        data["_path"] = str(f)
        out.append(data)
    if not out and strict:
        raise ValueError(f"no evaluation results ({' or '.join(protocols)}) found in "
                         f"{', '.join(map(str, sorted(given)))}")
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
    ci = s.get("ci95")
    v1 = " (v1)" if r.get("protocol") != PROTOCOL else ""  # the sampler reseeded alike at every episode
    return (f"{100 * s['mean']:.1f} ± {100 * s['std']:.1f}" + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else "")
            + v1)


def report(paths: str | Path | Iterable[str | Path], results: list[dict[str, Any]] | None = None) -> tuple[str, str]:
    """(Markdown, CSV) of the results in ``paths`` (files and/or directories) in the Table 2
    layout: success-at-end mean ± std over seeds and the 95% t-interval over seeds, percent."""
    results = load_results(paths) if results is None else results
    rows, archs, cells = table(results)
    n_seeds = sorted({r["seeds"] for r in results})
    n_eps = sorted({r["episodes_per_seed"] for r in results})
    caption = ("Success rate at episode end, % (mean ± std over "
               f"{'/'.join(map(str, n_seeds))} seeds x {'/'.join(map(str, n_eps))} episodes, [95% t-interval over "
               f"seeds]; {PROTOCOL}; cells marked (v1) under {PROTOCOLS[1]}, whose episodes of a seed shared "
               "one sampler noise sequence).")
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
    w.writerow(["category", "task"] + [f"{a} {stat}" for a in archs for stat in ("mean", "std", "ci95_lo", "ci95_hi")])
    for cat, name in rows:
        vals = []
        for a in archs:
            r = cells.get((name, a))
            if r is None:
                vals += [""] * 4
                continue
            s, ci = r["success_at_end"], r["success_at_end"].get("ci95") or ["", ""]
            vals += [f"{100 * s['mean']:.2f}", f"{100 * s['std']:.2f}",
                     *(f"{100 * c:.2f}" if c != "" else "" for c in ci)]
        w.writerow([cat, name] + vals)
    return "\n".join(md) + "\n", buf.getvalue()


# --------------------------------------------------------------------------------------------
# Tables 3-5: world models


def _num(x: float | None, fmt: str = "{:.1f}") -> str:
    return MISSING if x is None else fmt.format(x)


def _pct(block: dict[str, Any] | None, sign: str = "") -> str:
    """``mean ± std [95% interval]`` of a per-seed stats block, in % (points)."""
    if not block:
        return MISSING
    ci = block.get("ci95")
    tail = f" [{100 * ci[0]:{sign}.0f}, {100 * ci[1]:{sign}.0f}]" if ci else ""
    mean = round(100 * block["mean"], 9) + 0.0  # no "-0.0" from a difference that is zero up to rounding
    return f"{mean:{sign}.1f} ± {100 * block['std']:.1f}{tail}"


def _of_tasks(n: int, n_all: int) -> str:
    """`` (n/N tasks)`` where a Table 3 mean covers fewer than the row's tasks."""
    return "" if n in (0, n_all) else f" ({n}/{n_all} tasks)"


def _merge_wm(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """One result from two evaluations of the same world-model checkpoint that measured
    disjoint metrics (e.g. FVD and CLRS in one file, the slower reachability gain in another)."""
    where = f"{a['model']} on {a['task']} / {a['sensor']}: {a['_path']} and {b['_path']}"
    if (a.get("run"), a.get("checkpoint_step")) != (b.get("run"), b.get("checkpoint_step")):
        raise ValueError(f"two results for {where} come from different runs or checkpoints")
    shared = set(a.get("metrics", ())) & set(b.get("metrics", ()))
    if shared:
        raise ValueError(f"two results for {where} both measure {', '.join(sorted(shared))}")
    merged = {**a, **{k: v for k, v in b.items() if v is not None and a.get(k) is None}}
    merged["metrics"] = list(a.get("metrics", ())) + list(b.get("metrics", ()))
    merged["_path"] = f"{a['_path']} + {b['_path']}"
    return merged


def idm_label(r: dict[str, Any]) -> str:
    """The IDM a world-model result's CLRS used, by what it reads and the DART noise of its
    demonstrations: ``idm (camera+touch)``, ``idm (camera; DART 0.1)``; plain ``idm`` for results
    written before ``idm_inputs`` was recorded."""
    inputs = r.get("idm_inputs")
    if not inputs:
        return "idm"
    noise = r.get("idm_action_noise") or 0.0
    return f"idm ({'+'.join(inputs)}{f'; DART {noise:g}' if noise else ''})"


def wm_report(paths: str | Path | Iterable[str | Path], results: list[dict[str, Any]] | None = None) -> tuple[str, str]:
    """(Markdown, CSV) of world-model results (``tacbench wm eval``): Table 3 (models x FVD,
    tactile FD, CLRS, R, averaged over tasks), Table 4 (CLRS per task), Table 5 (R per task)."""
    results = load_results(paths, (WM_PROTOCOL,)) if results is None else results
    cells: dict[tuple[str, str], dict[str, Any]] = {}
    extra: dict[tuple[str, str], dict[str, Any]] = {}  # Table 5's extra rows: R's ceiling, other goals
    for r in results:
        key = (idm_label(r) if r["model"] == "idm" else r["model"], f"{r['task']} / {r['sensor']}")
        goal = (r.get("reachability") or {}).get("goal_frame", "held_success")
        if r["model"] == "simulator" or goal != "held_success":
            label = "simulator as W (ceiling)" if r["model"] == "simulator" else r["model"]
            label += "" if goal == "held_success" else f", {goal} goal"
            if (label, key[1]) in extra:
                raise ValueError(f"two results for {label} on {key[1]}: {extra[label, key[1]]['_path']} and "
                                 f"{r['_path']}")
            extra[label, key[1]] = r
            continue
        cells[key] = _merge_wm(cells[key], r) if key in cells else r
    # An IDM's own result (`wm eval` without a world model) fills only the oracle/random-goal rows;
    # the simulator's (`--predictor simulator`) and R with another goal than the paper's (v* at
    # held success) only extra rows of Table 5.
    models = sorted({m for m, _ in cells if not m.startswith("idm") and m != "simulator"},
                    key=lambda m: (WM_ORDER.index(m) if m in WM_ORDER else 9, m))
    tasks = sorted({t for _, t in (*cells, *extra)})

    # Table 3 averages over the tasks that every model was evaluated on, so that its rows compare
    # like with like; the other tasks appear in Tables 4 and 5 only.
    common = [t for t in tasks if all((m, t) in cells for m in models)]
    scope = ("no world model measured yet" if not models else
             f"means over the tasks every model was evaluated on: {', '.join(common)}" if common else
             "no task has every model: means over each model's own tasks")

    def values(model: str, get) -> list[float]:
        vals = [get(cells[model, t]) for t in (common or tasks) if (model, t) in cells]
        return [v for v in vals if v is not None]

    def mean_of(model: str, get) -> float | None:
        vals = values(model, get)
        return sum(vals) / len(vals) if vals else None

    clrs = lambda r: r["clrs"]["mean"] if r.get("clrs") else None
    gain = lambda r: r.get("reachability_gain")
    md = [f"Table 3: world models ({scope}). FVD and tactile FD "
          "lower is better; CLRS and R (reachability gain) in % points, higher is better; a cell measured on "
          "fewer of these tasks says on how many.", "",
          "FVD floor: real held-out vs real training windows (what a perfect model scores). Phantom / missed: "
          "% of the frames without / with real contact where the imagined touch shows / lacks it "
          "(tacbench.worldmodels.contact).", "",
          "| model | FVD ↓ | FVD floor | tactile FD ↓ | phantom % ↓ | missed % ↓ | CLRS % ↑ | R ↑ |",
          "|---|---|---|---|---|---|---|---|"]
    rows = []
    phantom = lambda key: lambda r: (r.get("phantom_contact") or {}).get(key)
    pct = lambda x: None if x is None else 100 * x
    for m in models:
        f = mean_of(m, lambda r: r.get("fvd"))
        floor = mean_of(m, lambda r: r.get("fvd_real_floor"))
        tf = mean_of(m, lambda r: r.get("tactile_fd"))
        ph, mi = mean_of(m, phantom("phantom_rate")), mean_of(m, phantom("missed_rate"))
        c = mean_of(m, clrs)
        g = mean_of(m, gain)
        of = lambda get, m=m: _of_tasks(len(values(m, get)), len([t for t in (common or tasks) if (m, t) in cells]))
        md.append(f"| {m} | {_num(f)} | {_num(floor)} | {_num(tf, '{:.2f}')} | {_num(pct(ph))} | {_num(pct(mi))} | "
                  f"{_num(pct(c))}{of(clrs)} | {_num(pct(g), '{:+.1f}')}{of(gain)} |")
        rows.append(["table3", m, "mean", f, tf, c, g, floor, ph, mi])
    def gain_cell(r: dict[str, Any]) -> str:
        if gain(r) is None:
            return MISSING
        reach = r["reachability"]
        return (f"{_pct(reach['gain'], '+')} ({100 * reach['s_base']['mean']:.0f} → "
                f"{100 * reach['s_opt']['mean']:.0f})")

    for title, get in (("Table 4: CLRS per task, % (mean ± std over seeds [95% t-interval]).",
                        lambda r: _pct(r.get("clrs"))),
                       ("Table 5: reachability gain R = S_opt - S_base per task, % points (mean ± std over "
                        "seeds [95% t-interval] (S_base → S_opt, %)).", gain_cell)):
        md += ["", title, "", "| model | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
        for m in models:
            md.append(f"| {m} | " + " | ".join(get(cells[m, t]) if (m, t) in cells else MISSING for t in tasks) + " |")
        if title.startswith("Table 5"):
            for label in sorted({lb for lb, _ in extra}, key=lambda lb: (lb.startswith("simulator"), lb)):
                md.append(f"| {label} | " + " | ".join(
                    gain_cell(extra[label, t]) if (label, t) in extra else MISSING for t in tasks) + " |")
        if title.startswith("Table 4"):  # each IDM with the true and with random goals, where measured
            idm_first = sorted(cells.items(), key=lambda c: not c[0][0].startswith("idm"))  # its own result first
            labels = sorted({idm_label(r) for r in results if r.get("clrs_oracle") or r.get("clrs_random")})
            for label in labels:
                for kind in ("oracle", "random"):
                    row = [next((_pct(r[f"clrs_{kind}"]) for (_, t2), r in idm_first if t2 == t
                                 and idm_label(r) == label and r.get(f"clrs_{kind}")), None) for t in tasks]
                    if any(row):
                        md.append(f"| {label.replace('idm', 'IDM', 1)}, {kind} goals | "
                                  + " | ".join(x or MISSING for x in row) + " |")
    for (m, t), r in sorted({**cells, **extra}.items()):
        rows.append(["per_task", m, t, r.get("fvd"), r.get("tactile_fd"), clrs(r), gain(r), r.get("fvd_real_floor"),
                     phantom("phantom_rate")(r), phantom("missed_rate")(r)])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "model", "task", "fvd", "tactile_fd", "clrs", "reachability_gain", "fvd_real_floor",
                "phantom_rate", "missed_rate"])
    for row in rows:
        w.writerow(["" if v is None else v for v in row])
    return "\n".join(md) + "\n", buf.getvalue()
