"""The paper's Table 2 as a product: one resumable queue of collections, trainings and
evaluations (``run(Table2Config)`` / ``tacbench table2 run``) and the small files that define each
cell, committed under one folder; the table is generated from them by
:mod:`tacbench.evaluation.table2_report` (``tacbench table2 report``).

A **cell** is (task, architecture, input): ``input`` is a tactile output mode of the sensor
(``image``: FlexiTac's 16x16 pressure maps; ``summary``; ``force_field``; see
``tacbench.sensors.outputs``) or ``notouch`` (``--modalities proprio``: the visible state and
proprioception only, trained on the store of the recipe's touch input, whose state and actions
are the same in every mode's store: touch is read-only). Its name is ``<policy>_<input>``, and
``<policy>_<input>_seed<k>`` for training seed k > 0 (``train_seeds``: the training-seed spread,
a row of its own; the table's cells are training seed 0).

The recipe (the CPU recipe of docs/policies.md): per task, ``demos`` noise-injected expert
demonstrations (``--action-noise 0.1``) with the visible state and no camera, one store per
touch input; the ``cpu`` preset; the frozen evaluation protocol v2 (``tacbench eval``), 3 seeds
x 50 episodes by default.

Files::

    RUNS/<task>/data_<input>/            the episode store (large; not committed)
    RUNS/<task>/<cell>/                  the training run (checkpoints; not committed)
    RUNS/<task>/<cell>.{train,eval}.log  the commands' output
    RESULTS/<task>/collect_<input>.json  what the collection made (episodes, attempts, seeds)
    RESULTS/<task>/<cell>/eval.json      the evaluation (protocol v2, every episode)
    RESULTS/<task>/<cell>/config.json    the training configuration, feature spec, normaliser
    RESULTS/<task>/<cell>/loss.csv       the loss log
    RESULTS/<task>/<cell>/sessions.jsonl each training session: steps/s, threads, the machine

A cell is done when ``RESULTS/<task>/<cell>/eval.json`` holds a v2 evaluation with the
configured seeds and episodes; rerunning the same command skips it, resumes an interrupted
training from its checkpoint, reopens a finished store, and fills the rest. Every job is a
``tacbench`` subprocess run by the project's job runner (:mod:`tacbench.jobs`): local worker
processes with one BLAS and one torch thread each (``backend="process"``), or Ray tasks
(``backend="ray"``; RUNS and RESULTS must then be on a file system every node sees).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tacbench.evaluation.policy_eval import PROTOCOL
from tacbench.jobs import BACKENDS, open_pool

# The paper's published Table 2 (success, 200 demonstrations, 3 seeds x 50 rollouts, 224x224 RGB
# + tactile images): the anchor our table is compared with, not a figure of ours.
PAPER_TABLE2: dict[str, dict[str, float]] = {
    "peg_insertion": {"transformer": 0.12, "early_fusion": 0.06, "cp": 0.14, "cma": 0.10},
    "usb_insertion": {"transformer": 0.22, "early_fusion": 0.06, "cp": 0.08, "cma": 0.08},
    "plug_insertion": {"transformer": 0.18, "early_fusion": 0.10, "cp": 0.14, "cma": 0.10},
    "ball_classification": {"transformer": 0.66, "early_fusion": 0.74, "cp": 0.82, "cma": 0.68},
    "gears_assembly": {"transformer": 0.10, "early_fusion": 0.02, "cp": 0.06, "cma": 0.04},
    "bulb_assembly": {"transformer": 0.04, "early_fusion": 0.04, "cp": 0.02, "cma": 0.06},
    "screw_nut_bolt": {"transformer": 0.22, "early_fusion": 0.16, "cp": 0.28, "cma": 0.06},
}
TASKS = (*PAPER_TABLE2, "stack_cube", "object_search")
ARCHS = ("transformer", "early_fusion", "cp", "cma")
TOUCH_INPUTS = ("image", "summary", "force_field")
NOTOUCH = "notouch"
INPUTS = (*TOUCH_INPUTS, NOTOUCH)
# The recipe's touch input (chosen by measurement: benchmarks/RESULTS.md, "Touch input").
DEFAULT_TOUCH = "image"
EVAL_PROTOCOL = PROTOCOL  # `tacbench eval`'s protocol (v2: a policy seed per episode)


@dataclass(frozen=True)
class Table2Config:
    """Attributes:
        runs: where stores, checkpoints and logs go (large; not committed).
        results: where each cell's small files go (committed; the table is made from them).
        tasks, policies: the rows and architectures to fill.
        inputs: the cell variants per (task, policy): tactile modes and/or ``notouch``.
        sensor: the tactile sensor of every store.
        demos: successful demonstrations per store (the paper: 200).
        action_noise: DART noise of the collection (normalised units).
        episodes, seeds: the evaluation (the paper: 50 x 3).
        steps: training steps (None: the ``cpu`` preset's per architecture).
        max_steps: control steps per evaluation episode (None: the task's episode length).
        workers: jobs side by side (each one process with one torch thread).
        threads: torch threads per job.
        backend, ray_address: where jobs run (``process`` | ``ray``).
        train_seeds: training seeds per cell (weights, batch order, noise); seed 0 is the table's
            cell, others are named ``..._seed<k>`` and reported as the training-seed spread.
        cells: only these cell names (``<policy>_<input>``; empty: every cell of the grid).
        dry_run: list the jobs without running them.
        progress: print a line per finished job.
    """

    runs: str = "runs/table2"
    results: str = "benchmarks/results/table2"
    tasks: tuple[str, ...] = TASKS
    policies: tuple[str, ...] = ARCHS
    inputs: tuple[str, ...] = (DEFAULT_TOUCH, NOTOUCH)
    sensor: str = "flexitac"
    demos: int = 200
    action_noise: float = 0.1
    episodes: int = 50
    seeds: int = 3
    steps: int | None = None
    max_steps: int | None = None
    workers: int = 2
    threads: int = 1
    backend: str = "process"
    ray_address: str = "auto"
    train_seeds: tuple[int, ...] = (0,)
    cells: tuple[str, ...] = field(default_factory=tuple)
    dry_run: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        from tacbench.policies.registry import list_policies
        from tacbench.tasks import get_task

        for t in self.tasks:
            get_task(t)  # ValueError listing the valid tasks
        bad = [p for p in self.policies if p not in list_policies()]
        if bad:
            raise ValueError(f"unknown policies {bad}; choose from {list_policies()}")
        bad = [i for i in self.inputs if i not in INPUTS]
        if bad:
            raise ValueError(f"unknown inputs {bad}; choose from {list(INPUTS)}")
        for name in ("demos", "episodes", "seeds", "workers", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"Table2Config.{name} must be >= 1, got {getattr(self, name)}")
        if not self.train_seeds or any(k < 0 for k in self.train_seeds):
            raise ValueError(f"Table2Config.train_seeds must be seeds >= 0, got {self.train_seeds}")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"Table2Config.steps must be >= 1 or None, got {self.steps}")
        if self.backend not in BACKENDS:
            raise ValueError(f"Table2Config.backend must be one of {BACKENDS}, got {self.backend!r}")


@dataclass(frozen=True)
class Cell:
    task: str
    policy: str
    input: str
    seed: int = 0

    @property
    def name(self) -> str:
        return f"{self.policy}_{self.input}" + (f"_seed{self.seed}" if self.seed else "")

    @property
    def store_input(self) -> str:
        """The touch input of the store it trains on (``notouch`` uses the recipe's)."""
        return DEFAULT_TOUCH if self.input == NOTOUCH else self.input


def cells_of(cfg: Table2Config) -> list[Cell]:
    """The cells in queue order: per policy, per input, every task (so the first architecture's
    row is filled before the next)."""
    out = [Cell(t, p, i, k) for k in cfg.train_seeds for p in cfg.policies for i in cfg.inputs for t in cfg.tasks]
    return [c for c in out if not cfg.cells or c.name in cfg.cells]


# ---------------------------------------------------------------------------------------------
# Jobs: each a `tacbench` subprocess


def store_dir(cfg: Table2Config, task: str, touch: str) -> Path:
    return Path(cfg.runs) / task / f"data_{touch}"


def run_dir(cfg: Table2Config, cell: Cell) -> Path:
    return Path(cfg.runs) / cell.task / cell.name


def result_dir(cfg: Table2Config, cell: Cell) -> Path:
    return Path(cfg.results) / cell.task / cell.name


def collect_args(cfg: Table2Config, task: str, touch: str) -> list[str]:
    return ["collect", "--task", task, "--sensor", cfg.sensor, "--episodes", str(cfg.demos), "--workers", "1",
            "--action-noise", str(cfg.action_noise), "--env-option", "obs_state=True",
            "--env-option", "observe_rgb=False", "--env-option", f"tactile_mode={touch}",
            "--out", str(store_dir(cfg, task, touch)), "--no-progress"]


def train_args(cfg: Table2Config, cell: Cell) -> list[str]:
    args = ["train", "--policy", cell.policy, "--preset", "cpu", "--data", str(store_dir(cfg, cell.task,
                                                                                         cell.store_input)),
            "--out", str(run_dir(cfg, cell)), "--device", "cpu", "--threads", str(cfg.threads), "--no-progress"]
    if cell.input == NOTOUCH:
        args += ["--modalities", "proprio"]
    if cfg.steps is not None:
        args += ["--steps", str(cfg.steps)]
    if cell.seed:
        args += ["--seed", str(cell.seed)]
    return args


def eval_args(cfg: Table2Config, cell: Cell) -> list[str]:
    args = ["eval", "--run", str(run_dir(cfg, cell)), "--episodes", str(cfg.episodes), "--seeds", str(cfg.seeds),
            "--workers", "1", "--threads", str(cfg.threads), "--video-episodes", "0",
            "--out", str(run_dir(cfg, cell) / "eval.json"), "--no-progress"]
    if cfg.max_steps is not None:
        args += ["--max-steps", str(cfg.max_steps)]
    return args


def _run_command(_spec: Any, job: tuple[list[str], str, str]) -> dict[str, Any]:
    """One job: ``python -m tacbench ARGS`` with its output in ``log``; ``out``: where stdout's
    JSON goes (or empty). Raises with the log's tail when the command fails."""
    args, log, out = job
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.run([sys.executable, "-m", "tacbench", *args], stdout=subprocess.PIPE, stderr=f,
                              text=True, check=False)
        f.write(proc.stdout)
    if proc.returncode != 0:
        tail = Path(log).read_text()[-2000:]
        raise RuntimeError(f"`tacbench {' '.join(args)}` exited with {proc.returncode}; log {log}:\n{tail}")
    if out:
        Path(out).write_text(proc.stdout)
    return {"wall_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------------------
# State of the queue, read from the files


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def cell_done(cfg: Table2Config, cell: Cell) -> bool:
    r = read_json(result_dir(cfg, cell) / "eval.json")
    return bool(r and r.get("protocol") == EVAL_PROTOCOL and r.get("episodes_per_seed") == cfg.episodes
                and r.get("seeds") == cfg.seeds)


def store_done(cfg: Table2Config, task: str, touch: str) -> bool:
    r = read_json(Path(cfg.results) / task / f"collect_{touch}.json")
    return bool(r and r.get("complete") and r.get("episodes", 0) >= cfg.demos
                and store_dir(cfg, task, touch).is_dir())


def export_cell(cfg: Table2Config, cell: Cell) -> Path:
    """Copy a finished cell's small files from RUNS into RESULTS (``eval.json`` last, since it
    marks the cell done)."""
    src, dst = run_dir(cfg, cell), result_dir(cfg, cell)
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "loss.csv", "sessions.jsonl"):
        if (src / name).is_file():
            shutil.copyfile(src / name, dst / name)
    res = json.loads((src / "eval.json").read_text())
    res.pop("videos", None)
    for ep in res.get("episodes", []):
        ep.pop("video", None)
        ep.pop("worker", None)
    (dst / "eval.json").write_text(json.dumps(res, indent=1) + "\n")
    return dst


def store_digest(path: str | Path) -> dict[str, str]:
    """sha256 over the stored episodes' seeds and per-array checksums, in episode order: of the
    whole store (``all``) and of what every touch input's store shares (``shared``: state,
    proprio, action, reward, success). Runs are not committed, so a store is recollected in each
    new session; equal digests prove it is the store an earlier cell trained on, and equal
    ``shared`` digests across inputs prove their stores differ only in touch."""
    import hashlib

    from tacbench.data.store import EpisodeStore

    whole, shared = hashlib.sha256(), hashlib.sha256()
    for rec in EpisodeStore.open(path).episodes():
        sums = rec.attrs.get("checksums", {})
        for h, keys in ((whole, sorted(sums)), (shared, [k for k in sorted(sums) if not k.startswith("tactile")])):
            h.update(f"{rec.seed}:{rec.length};".encode() + ";".join(f"{k}={sums[k]}" for k in keys).encode())
    return {"all": whole.hexdigest(), "shared": shared.hexdigest()}


def export_store(cfg: Table2Config, task: str, touch: str, collect_json: Path) -> None:
    """The collection's summary (episodes, attempts, the base seed) and the store's digest
    (:func:`store_digest`) as RESULTS/<task>/collect_<input>.json."""
    data = json.loads(collect_json.read_text())
    data.pop("out", None)
    data["store"] = str(store_dir(cfg, task, touch))
    data["digest"] = store_digest(store_dir(cfg, task, touch))
    dst = Path(cfg.results) / task / f"collect_{touch}.json"
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(json.dumps(data, indent=1) + "\n")


# ---------------------------------------------------------------------------------------------
# The driver


def plan(cfg: Table2Config) -> list[tuple[str, Any]]:
    """The jobs still to run, in order, as (kind, what): ``collect`` (task, input), ``train`` and
    ``eval`` (a cell). A training that is already complete returns at once when rerun."""
    jobs: list[tuple[str, Any]] = []
    stores: set[tuple[str, str]] = set()
    for c in cells_of(cfg):
        if cell_done(cfg, c):
            continue
        key = (c.task, c.store_input)
        if key not in stores and not store_done(cfg, *key):
            jobs.append(("collect", key))
        stores.add(key)
        jobs += [("train", c), ("eval", c)]
    return jobs


def run(cfg: Table2Config) -> dict[str, Any]:
    """Run what is missing of the table (see the module docstring); returns counts and failures.
    Jobs run side by side in dependency order: a store before its trainings, a training before
    its evaluation. A failed job is reported and its cell skipped; the others go on."""
    todo = plan(cfg)
    cells = cells_of(cfg)
    summary: dict[str, Any] = {"cells": len(cells), "done_before": sum(cell_done(cfg, c) for c in cells),
                               "jobs": len(todo), "finished": [], "failed": []}
    if cfg.dry_run or not todo:
        summary["plan"] = [f"{k} {v[0]}/{v[1]}" if k == "collect" else f"{k} {v.task}/{v.name}" for k, v in todo]
        return summary
    pending = list(todo)
    running: dict[int, tuple[str, Any]] = {}
    finished: set[tuple[str, Any]] = set()
    failed_keys: set[Any] = set()
    t0 = time.perf_counter()

    def ready(job: tuple[str, Any]) -> bool:
        kind, what = job
        if kind == "collect":
            return True
        if (what.task, what.store_input) in failed_keys or what in failed_keys:
            return False
        store = ("collect", (what.task, what.store_input))
        if store in pending or store in running.values():
            return False
        return kind == "train" or ("train", what) in finished

    def command(job: tuple[str, Any]) -> tuple[list[str], str, str]:
        kind, what = job
        if kind == "collect":
            task, touch = what
            base = Path(cfg.runs) / task / f"collect_{touch}"
            return collect_args(cfg, task, touch), f"{base}.log", f"{base}.json"
        base = str(run_dir(cfg, what))
        if kind == "train":
            return train_args(cfg, what), f"{base}.train.log", f"{base}.train.json"
        return eval_args(cfg, what), f"{base}.eval.log", ""

    def say(msg: str) -> None:
        if cfg.progress:
            print(f"[table2 {time.perf_counter() - t0:7.0f} s] {msg}", flush=True)

    pool = open_pool(cfg.backend, cfg.workers, _run_command, None, ray_address=cfg.ray_address,
                     purpose="the Ray backend of tacbench table2")
    next_id = 0
    try:
        while pending or running:
            while pool.free() > 0:
                job = next((j for j in pending if ready(j)), None)
                if job is None:
                    break
                pending.remove(job)
                running[next_id] = job
                pool.submit(next_id, command(job))
                say(f"start {job[0]} {_what(job)}")
                next_id += 1
            if not running:  # nothing can start: the rest depends on failed jobs
                break
            for o in pool.wait(timeout=5.0):
                job = running.pop(o.key)
                kind, what = job
                if not o.ok:
                    failed_keys.add(what)
                    summary["failed"].append({"job": f"{kind} {_what(job)}", "error": o.error[-2000:]})
                    say(f"FAILED {kind} {_what(job)}: {o.error.splitlines()[0] if o.error else o.kind}")
                    continue
                finished.add(job)
                if kind == "collect":
                    task, touch = what
                    export_store(cfg, task, touch, Path(cfg.runs) / task / f"collect_{touch}.json")
                elif kind == "eval":
                    export_cell(cfg, what)
                summary["finished"].append(f"{kind} {_what(job)}")
                done = sum(cell_done(cfg, c) for c in cells)
                say(f"done {kind} {_what(job)} in {o.value['wall_s']:.0f} s ({done}/{len(cells)} cells)")
    finally:
        pool.close()
    summary["done_after"] = sum(cell_done(cfg, c) for c in cells)
    summary["skipped"] = [f"{k} {_what((k, v))}" for k, v in pending]
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def _what(job: tuple[str, Any]) -> str:
    kind, what = job
    return f"{what[0]}/data_{what[1]}" if kind == "collect" else f"{what.task}/{what.name}"


def status(cfg: Table2Config) -> list[dict[str, Any]]:
    """One row per cell: done (evaluated and exported), trained (a final checkpoint), or pending."""
    from tacbench.training.checkpoint import latest_checkpoint

    rows = []
    for c in cells_of(cfg):
        state = "pending"
        if cell_done(cfg, c):
            state = "done"
        elif latest_checkpoint(run_dir(cfg, c)) is not None:
            state = "training"
        rows.append({"task": c.task, "cell": c.name, "state": state})
    return rows
