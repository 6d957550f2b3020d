"""`tacbench table2`: the resumable queue (collect -> train -> eval -> committed files), its state,
and the table made from the committed files (which RESULTS.md and the README must show exactly)."""

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("zarr")

from tacbench.evaluation import table2, table2_report
from tacbench.evaluation.table2 import Cell, Table2Config

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "benchmarks" / "results" / "table2"


def _tiny(tmp_path, **kw) -> Table2Config:
    base = dict(runs=str(tmp_path / "runs"), results=str(tmp_path / "results"), tasks=("stack_cube",),
                policies=("transformer",), inputs=("image", "notouch"), demos=1, steps=3, episodes=1, seeds=2,
                max_steps=8, workers=2, progress=False)
    return Table2Config(**{**base, **kw})


@pytest.fixture(scope="module")
def tiny_table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("table2")
    cfg = _tiny(tmp)
    return cfg, table2.run(cfg)


def test_the_queue_fills_every_cell_and_writes_the_committed_files(tiny_table):
    cfg, res = tiny_table
    assert res["failed"] == [] and res["done_after"] == 2 and res["done_before"] == 0
    assert res["finished"][0] == "collect stack_cube/data_image"  # the store before its trainings
    for name in ("transformer_image", "transformer_notouch"):
        d = Path(cfg.results) / "stack_cube" / name
        ev = json.loads((d / "eval.json").read_text())
        assert ev["protocol"] == "tacbench-eval-v2" and ev["episodes_per_seed"] == 1 and ev["seeds"] == 2
        assert "videos" not in ev and all("video" not in e for e in ev["episodes"])
        train = json.loads((d / "config.json").read_text())["train"]
        assert train["steps"] == 3 and train["threads"] == 1 and train["preset"] == "cpu"
        assert train["data"].endswith("stack_cube/data_image")  # notouch trains on the recipe's store too
        session = json.loads((d / "sessions.jsonl").read_text().splitlines()[-1])
        assert session["torch_threads"] == 1 and session["step"] == 3 and session["machine"]["cores"] >= 1
        assert (d / "loss.csv").read_text().startswith("step,loss")
    mods = json.loads((Path(cfg.results) / "stack_cube" / "transformer_notouch" / "config.json").read_text())
    assert mods["train"]["policy_cfg"]["modalities"] == ["proprio"]
    collect = json.loads((Path(cfg.results) / "stack_cube" / "collect_image.json").read_text())
    assert collect["episodes"] == 1 and collect["complete"]
    digest = table2.store_digest(Path(cfg.runs) / "stack_cube" / "data_image")
    assert collect["digest"] == digest and len(digest["all"]) == 64 and digest["all"] != digest["shared"]


def test_the_store_digest_tells_stores_apart_and_sees_what_inputs_share(tmp_path):
    from tacbench.data import CollectConfig, collect

    made = {}
    for mode in ("image", "summary"):
        out = tmp_path / mode
        collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=1, workers=1, out=str(out),
                              progress=False, env_options=(("obs_state", True), ("observe_rgb", False),
                                                                        ("tactile_mode", mode))))
        made[mode] = table2.store_digest(out)
    assert made["image"]["shared"] == made["summary"]["shared"]  # touch is read-only
    assert made["image"]["all"] != made["summary"]["all"]


def test_a_rerun_resumes_and_runs_nothing_done(tiny_table):
    cfg, _ = tiny_table
    assert table2.plan(cfg) == []
    again = table2.run(cfg)
    assert again["jobs"] == 0 and again["done_before"] == 2
    assert [r["state"] for r in table2.status(cfg)] == ["done", "done"]
    # more episodes make the cells stale: evaluate again (the training returns at once)
    more = table2.plan(Table2Config(**{**cfg.__dict__, "episodes": 2}))
    assert [k for k, _ in more] == ["train", "eval", "train", "eval"]


def test_the_report_reads_the_committed_files(tiny_table):
    cfg, _ = tiny_table
    md = table2_report.report(cfg.results)
    assert "| stack_cube |" in md and "Touch ablation" in md and "Fisher" in md
    assert "0/2 | 0/2" in md or "/2 |" in md
    assert table2_report.summary(cfg.results).startswith("2 cells on 1 tasks")


def test_a_failed_job_is_reported_and_the_rest_goes_on(tmp_path):
    cfg = _tiny(tmp_path, tasks=("stack_cube",), inputs=("notouch",), steps=3)
    bad = Path(cfg.runs) / "stack_cube" / "data_image"
    bad.parent.mkdir(parents=True)
    bad.write_text("not a store")  # the store's path is taken by a file: the collection fails
    res = table2.run(cfg)
    assert [f["job"] for f in res["failed"]] == ["collect stack_cube/data_image"]
    assert "exited with" in res["failed"][0]["error"]
    assert res["skipped"] == ["train stack_cube/transformer_notouch", "eval stack_cube/transformer_notouch"]
    assert res["done_after"] == 0


def test_cells_and_config_checks(tmp_path):
    cfg = _tiny(tmp_path, tasks=("stack_cube", "peg_insertion"), policies=("transformer", "cma"),
                inputs=("summary", "notouch"))
    cells = table2.cells_of(cfg)
    assert cells[0] == Cell("stack_cube", "transformer", "summary") and len(cells) == 8
    assert Cell("peg_insertion", "cma", "notouch").store_input == table2.DEFAULT_TOUCH
    args = table2.train_args(cfg, Cell("peg_insertion", "cma", "notouch"))
    assert args[args.index("--modalities") + 1] == "proprio" and args[args.index("--threads") + 1] == "1"
    assert "tactile_mode=summary" in table2.collect_args(cfg, "stack_cube", "summary")
    with pytest.raises(ValueError, match="unknown task"):
        Table2Config(tasks=("nope",))
    with pytest.raises(ValueError, match="unknown inputs"):
        Table2Config(inputs=("smell",))
    with pytest.raises(ValueError, match="unknown policies"):
        Table2Config(policies=("mlp",))
    with pytest.raises(ValueError, match="episodes"):
        Table2Config(episodes=0)
    with pytest.raises(ValueError, match="train_seeds"):
        Table2Config(train_seeds=())
    seeds = _tiny(tmp_path, inputs=("image",), train_seeds=(0, 2))
    assert [c.name for c in table2.cells_of(seeds)] == ["transformer_image", "transformer_image_seed2"]
    args = table2.train_args(seeds, table2.cells_of(seeds)[1])
    assert args[args.index("--seed") + 1] == "2" and args[args.index("--out") + 1].endswith("transformer_image_seed2")


def test_generated_blocks_are_written_and_checked(tiny_table, tmp_path):
    cfg, _ = tiny_table
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- table2:begin -->\nstale\n<!-- table2:end -->\ntail\n"
                   "<!-- table2-summary:begin -->\n<!-- table2-summary:end -->\n")
    assert table2_report.update_docs(cfg.results, [doc], check=True)  # stale: one problem named
    assert table2_report.update_docs(cfg.results, [doc]) == [f"{doc}: table2", f"{doc}: table2-summary"]
    text = doc.read_text()
    assert table2_report.report(cfg.results) in text and table2_report.summary(cfg.results) in text
    assert text.endswith("end -->\n")
    assert "stale" not in text and text.startswith("intro\n") and "tail\n" in text
    assert table2_report.update_docs(cfg.results, [doc], check=True) == []
    (tmp_path / "plain.md").write_text("no blocks")
    with pytest.raises(ValueError, match="no generated block"):
        table2_report.update_docs(cfg.results, [tmp_path / "plain.md"])


def test_results_md_and_readme_show_exactly_the_committed_table():
    """The table in RESULTS.md and the README's summary are `tacbench table2 report`'s output
    over the committed files: `tacbench table2 report --write README.md benchmarks/RESULTS.md`
    regenerates them when a cell changes."""
    if not any(COMMITTED.glob("*/*/eval.json")):
        pytest.skip("no committed Table 2 cells yet")
    docs = [REPO / "README.md", REPO / "benchmarks" / "RESULTS.md"]
    assert table2_report.update_docs(COMMITTED, docs, check=True) == []


def test_the_recipe_touch_input_is_the_measured_best():
    """DEFAULT_TOUCH is what the committed touch-input cells choose (RESULTS.md, "Touch input")."""
    choice = table2_report.touch_choice(COMMITTED) if any(COMMITTED.glob("*/*/eval.json")) else None
    if choice is None:
        pytest.skip("no task has two touch inputs committed yet")
    assert choice["choice"] == table2.DEFAULT_TOUCH, choice


def test_committed_notouch_cells_trained_on_what_the_recipe_store_shares():
    """A notouch cell may have trained on another input's store (the recipe's touch input when it
    ran); its state, proprioception and actions are the recipe store's exactly when the two
    stores' ``shared`` digests agree."""
    checked = 0
    for cfg_file in COMMITTED.glob(f"*/*_{table2.NOTOUCH}/config.json"):
        task = cfg_file.parent.parent
        used = Path(json.loads(cfg_file.read_text())["train"]["data"]).name.removeprefix("data_")
        recipe = task / f"collect_{table2.DEFAULT_TOUCH}.json"
        if used == table2.DEFAULT_TOUCH or not recipe.exists():
            continue
        digest = lambda f: json.loads(f.read_text())["digest"]["shared"]
        assert digest(task / f"collect_{used}.json") == digest(recipe), cfg_file
        checked += 1
    if not checked:
        pytest.skip("no committed notouch cell trained on another input's store")


def _eval(tmp, task, cell, successes, n=10, protocol="tacbench-eval-v2", n_sorted=None):
    from tacbench._protocol import pooled_stats, seed_stats

    outcome = [i < successes for i in range(n)]
    eps = [{"seed_index": i % 2, "episode": i // 2, "success": ok, "success_ever": ok,
            "final_info": {} if n_sorted is None else {"n_sorted": n_sorted[i]}} for i, ok in enumerate(outcome)]
    per_seed = [sum(e["success"] for e in eps if e["seed_index"] == s) / (n // 2) for s in range(2)]
    block = {**seed_stats(per_seed), "pooled": pooled_stats(outcome)}
    r = {"protocol": protocol, "task": task, "episodes_per_seed": n // 2, "seeds": 2, "success_at_end": block,
         "success_ever": block, "episodes": eps, "machine": {"cpu": "Test CPU", "cpu_family": 1}}
    d = tmp / task / cell
    d.mkdir(parents=True)
    (d / "eval.json").write_text(json.dumps(r))


def test_report_tables_from_synthetic_cells(tmp_path):
    _eval(tmp_path, "gears_assembly", "transformer_image", 8)
    _eval(tmp_path, "gears_assembly", "transformer_notouch", 1)
    _eval(tmp_path, "gears_assembly", "transformer_summary", 5)
    _eval(tmp_path, "gears_assembly", "transformer_image_seed1", 4)
    _eval(tmp_path, "ball_classification", "cma_image", 0, n_sorted=[1, 1, 0, 0, 2, 0, 0, 0, 0, 0])
    _eval(tmp_path, "peg_insertion", "cma_image", 2, protocol="tacbench-eval-v1")
    md = table2_report.report(tmp_path)
    lines = md.splitlines()
    row = next(x for x in lines if x.startswith("| gears_assembly | 80.0"))
    assert "| 10 |" in row  # the paper's transformer figure beside ours
    from tacbench._protocol import fisher_exact

    assert f"| gears_assembly | transformer | 8/10 | 1/10 | +70.0 | **{fisher_exact(8, 10, 1, 10):.3g}** |" in md
    assert any(x.startswith("| gears_assembly | transformer | 80.0") and "50.0" in x for x in lines)  # touch inputs
    assert "| gears_assembly | transformer_image | 0: 80.0, 1: 40.0 | 40.0 |" in md  # training-seed spread
    assert "| ball_classification | cma_image | 20.0 | 7 / 2 / 1 |" in md  # 4 of 20 balls sorted
    assert "(v1)" in next(x for x in lines if x.startswith("| peg_insertion | "))
    assert "Test CPU (family 1)" in md
    # the README summary: the best architecture per task with its no-touch twin
    assert "- gears_assembly: transformer 80.0" in table2_report.summary(tmp_path)
    # the touch choice: pooled over the pairs with every input measured (gears only; ball has one)
    choice = table2_report.touch_choice(tmp_path)
    assert choice["pairs"] == [("gears_assembly", "transformer")]
    assert choice["totals"] == {"image": (8, 10), "summary": (5, 10), "notouch": (1, 10)}
    assert (choice["choice"], choice["runner_up"]) == ("image", "summary")
    assert "Most successes: `image` (the recipe uses it)" in table2_report.touch_block(tmp_path)
    assert "(not significant at 0.05)" in table2_report.touch_block(tmp_path)  # 8/10 against 5/10
    _eval(tmp_path, "stack_cube", "transformer_image", 1)
    _eval(tmp_path, "stack_cube", "transformer_summary", 9)
    _eval(tmp_path, "stack_cube", "transformer_notouch", 0)
    choice = table2_report.touch_choice(tmp_path)
    assert choice["totals"]["summary"] == (14, 20) and choice["choice"] == "summary"
    if table2.DEFAULT_TOUCH != "summary":
        assert "it disagrees, change it" in table2_report.touch_block(tmp_path)
    (tmp_path / "stack_cube" / "x").mkdir(parents=True)
    (tmp_path / "stack_cube" / "x" / "eval.json").write_text("{}")
    with pytest.raises(ValueError, match="not an evaluation results file"):
        table2_report.report(tmp_path)
