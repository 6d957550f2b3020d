"""Results files -> Table 2 (tasks grouped by category x architectures), Markdown and CSV."""

import argparse
import csv
import io
import json

import pytest

from tacbench.evaluation.policy_eval import PROTOCOL
from tacbench.evaluation.report import TASK_CATEGORIES, category_of, report


def _result(task, policy, rates, label=None, sensor="flexitac"):
    mean = sum(rates) / len(rates)
    std = (sum((r - mean) ** 2 for r in rates) / (len(rates) - 1)) ** 0.5
    return {"protocol": PROTOCOL, "task": task, "sensor": sensor, "policy": policy, "label": label or policy,
            "seeds": len(rates), "episodes_per_seed": 50,
            "success_at_end": {"per_seed": rates, "mean": mean, "std": std, "ci95": None}}


CASES = [("stack_cube", "cma", [0.5, 0.6, 0.7]), ("stack_cube", "transformer", [0.2, 0.2, 0.2]),
         ("blind_insertion", "cma", [0.9, 1.0, 0.8]), ("peg_insertion", "transformer", [0.1, 0.3, 0.2]),
         ("my_task", "early_fusion", [0.0, 0.0, 0.3]),
         ("stack_cube", "cma", [0.4, 0.4, 0.4], "cma (touch=zero)")]


@pytest.fixture
def results_dir(tmp_path):
    for i, case in enumerate(CASES):
        (tmp_path / "sub").mkdir(exist_ok=True)
        (tmp_path / "sub" / f"r{i}.json").write_text(json.dumps(_result(*case)))
    (tmp_path / "sub" / "config.json").write_text(json.dumps({"train": {}}))  # not a result: skipped
    return tmp_path


def _md_rows(md):
    return [[c.strip() for c in line.strip("|").split("|")] for line in md.splitlines() if line.startswith("|")]


def test_categories_cover_the_registered_tasks():
    import tacbench

    covered = {t for ts in TASK_CATEGORIES.values() for t in ts}
    assert set(tacbench.list_tasks()) <= covered
    assert set(TASK_CATEGORIES) == {"occlusion", "force-critical", "in-hand", "bimanual"}
    assert category_of("stack_cube") == "force-critical" and category_of("blind_insertion") == "occlusion"
    assert category_of("my_task") == "other"


def test_markdown_has_every_cell_grouped_by_category(results_dir):
    md, _ = report(results_dir)
    rows = _md_rows(md)
    header = rows[0]
    assert header == ["task", "transformer", "early_fusion", "cma", "cma (touch=zero)"]
    body = [r for r in rows[2:]]
    names = [r[0] for r in body]
    assert names == ["**occlusion**", "blind_insertion", "**force-critical**", "stack_cube", "peg_insertion",
                     "**other**", "my_task"]
    cell = {r[0]: dict(zip(header[1:], r[1:])) for r in body}
    assert cell["stack_cube"] == {"transformer": "20.0 ± 0.0", "early_fusion": "–", "cma": "60.0 ± 10.0",
                                  "cma (touch=zero)": "40.0 ± 0.0"}
    assert cell["blind_insertion"]["cma"] == "90.0 ± 10.0" and cell["blind_insertion"]["transformer"] == "–"
    assert cell["peg_insertion"]["transformer"] == "20.0 ± 10.0"
    assert cell["my_task"]["early_fusion"] == "10.0 ± 17.3"
    assert "3 seeds x 50 episodes" in md


def test_csv_matches_the_table(results_dir):
    _, text = report([results_dir / "sub" / f"r{i}.json" for i in range(len(CASES))])
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [(r["category"], r["task"]) for r in rows] == [
        ("occlusion", "blind_insertion"), ("force-critical", "stack_cube"), ("force-critical", "peg_insertion"),
        ("other", "my_task")]
    sc = rows[1]
    assert float(sc["cma mean"]) == pytest.approx(60.0) and float(sc["cma std"]) == pytest.approx(10.0)
    assert sc["early_fusion mean"] == "" and float(sc["cma (touch=zero) mean"]) == pytest.approx(40.0)


def test_several_sensors_get_one_row_each(tmp_path):
    for i, s in enumerate(("flexitac", "gelsight_r15")):
        (tmp_path / f"{i}.json").write_text(json.dumps(_result("stack_cube", "cma", [0.5, 0.5], sensor=s)))
    names = [r[0] for r in _md_rows(report(tmp_path)[0])[2:]]
    assert names == ["**force-critical**", "stack_cube / flexitac", "stack_cube / gelsight_r15"]


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        report(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="no evaluation results"):
        report(tmp_path)
    (tmp_path / "cfg.json").write_text("{}")
    with pytest.raises(ValueError, match="not a"):
        report(tmp_path / "cfg.json")
    for i in range(2):
        (tmp_path / f"d{i}.json").write_text(json.dumps(_result("stack_cube", "cma", [0.5, 0.5])))
    with pytest.raises(ValueError, match="two results for cma on stack_cube"):
        report(tmp_path)


def test_report_cli_writes_files(results_dir, tmp_path, capsys):
    from tacbench.evaluation.cli import add_parsers

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command"))
    md_path, csv_path = tmp_path / "out" / "t.md", tmp_path / "out" / "t.csv"
    args = parser.parse_args(["report", str(results_dir / "sub"), "--out-md", str(md_path), "--out-csv", str(csv_path)])
    assert args.func(args) == 0
    md, text = report(results_dir)
    assert md_path.read_text() == md and csv_path.read_text() == text
    assert capsys.readouterr().out == md


def test_cells_show_the_95_percent_interval_when_results_have_one(tmp_path):
    from tacbench._protocol import seed_stats

    r = _result("stack_cube", "cma", [0.5, 0.6, 0.7])
    r["success_at_end"] = seed_stats([0.5, 0.6, 0.7])
    lo, hi = r["success_at_end"]["ci95"]
    (tmp_path / "a.json").write_text(json.dumps(r))
    md, table_csv = report(tmp_path)
    assert f"60.0 ± 10.0 [{100 * lo:.0f}, {100 * hi:.0f}]" in md and "95% t-interval" in md
    row = next(csv.DictReader(io.StringIO(table_csv)))
    assert float(row["cma ci95_lo"]) == pytest.approx(100 * lo, abs=0.01)
    assert float(row["cma ci95_hi"]) == pytest.approx(100 * hi, abs=0.01)


def test_ablation_labels_name_only_modalities_the_data_had():
    pytest.importorskip("torch")  # the policy configs live beside their torch modules
    import dataclasses

    from tacbench.evaluation.policy_eval import _variant_label
    from tacbench.policies.architectures import TransformerConfig

    cfg = dataclasses.replace(TransformerConfig(), modalities=("proprio",))
    assert _variant_label("transformer", cfg, (), ("touch", "proprio")) == "transformer (-touch)"
    assert _variant_label("transformer", cfg, ()) == "transformer (-vision, -touch)"
    assert _variant_label("transformer", TransformerConfig(), (("touch", "zero"),), ("touch", "proprio")) == \
        "transformer (touch=zero)"


def test_v1_results_stay_readable_and_are_labelled(tmp_path):
    from tacbench.evaluation.policy_eval import PROTOCOL_V1

    old = _result("stack_cube", "cma", [0.5, 0.6, 0.7])
    old["protocol"] = PROTOCOL_V1
    (tmp_path / "old.json").write_text(json.dumps(old))
    (tmp_path / "new.json").write_text(json.dumps(_result("stack_cube", "transformer", [0.2, 0.2, 0.2])))
    md, _ = report(tmp_path)
    rows = {r[0]: r for r in _md_rows(md)}
    header = _md_rows(md)[0]
    assert rows["stack_cube"][header.index("cma")].endswith("(v1)")
    assert not rows["stack_cube"][header.index("transformer")].endswith("(v1)")


def test_report_cli_writes_and_checks_the_generated_block(results_dir, tmp_path, capsys):
    """`tacbench report DIR --write F` fills F's <!-- policies:begin --> block with the report;
    `--check F` exits 1 while the block is stale and 0 once it is current."""
    from tacbench.evaluation.cli import add_parsers

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command"))
    doc = tmp_path / "doc.md"
    doc.write_text("head\n<!-- policies:begin -->\nold\n<!-- policies:end -->\ntail\n")
    run = lambda *a: (lambda args: args.func(args))(parser.parse_args(["report", str(results_dir), *a]))
    assert run("--check", str(doc)) == 1
    assert "differs from `tacbench report" in capsys.readouterr().err
    assert run("--write", str(doc)) == 0
    assert report(results_dir)[0] in doc.read_text() and "old" not in doc.read_text()
    assert run("--check", str(doc)) == 0
    (tmp_path / "plain.md").write_text("no block")
    with pytest.raises(ValueError, match="no generated block"):
        run("--write", str(tmp_path / "plain.md"))


def test_results_md_shows_exactly_the_committed_world_model_tables():
    """RESULTS.md's Tables 3-5 block is `tacbench report benchmarks/results/worldmodels`'s output
    over the committed files (`--write benchmarks/RESULTS.md` regenerates it)."""
    from pathlib import Path

    from tacbench.evaluation.docblocks import fill_blocks
    from tacbench.evaluation.report import WM_PROTOCOL, load_results, wm_report

    repo = Path(__file__).resolve().parents[2]
    committed = repo / "benchmarks" / "results" / "worldmodels"
    results = load_results(committed, (WM_PROTOCOL,), strict=False) if committed.is_dir() else []
    if not results:
        pytest.skip("no committed world-model results yet")
    made = {"worldmodels": wm_report(committed, results)[0]}
    assert fill_blocks([repo / "benchmarks" / "RESULTS.md"], made, "tacbench report", check=True) == []
