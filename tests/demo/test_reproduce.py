"""bench/reproduce.py: its sections of docs/results.md are replaced in place (the rest of the file
kept), and at toy scale (synthetic pushing data, seconds per trial) it drives both sweeps to
finished tables."""
from __future__ import annotations


import pytest

from crosshand.core.paths import REPO_ROOT
from support.bench_script import load_bench_script


def test_sections_are_replaced_in_place_and_other_text_is_kept(tmp_path):
    rp = load_bench_script("reproduce")
    f = tmp_path / "results.md"
    f.write_text("# Results\n\nhand-written intro\n\n<!-- reproduce:fig2 -->\nold fig2\n<!-- /reproduce:fig2 -->\n\ntail text\n")
    rp.write_sections(f, {"fig2": "## Fig. 2\nnew fig2", "fig4": "## Fig. 4\nfirst fig4"})
    text = f.read_text()
    assert "old fig2" not in text and "new fig2" in text and "first fig4" in text
    assert "hand-written intro" in text and "tail text" in text
    assert text.index("new fig2") < text.index("tail text") < text.index("first fig4")  # replaced where it was
    rp.write_sections(f, {"fig4": "## Fig. 4\nsecond fig4"})
    text = f.read_text()
    assert text.count("<!-- reproduce:fig4 -->") == 1 and "second fig4" in text and "first fig4" not in text


def test_table1_needs_the_cotraining_sweep(tmp_path):
    rp = load_bench_script("reproduce")
    with pytest.raises(SystemExit, match="run fig4 first"):
        rp.main(["--scale", "small", "--only", "table1", "--out", str(tmp_path), "--dry-run"])


@pytest.mark.slow
def test_toy_scale_drives_both_sweeps_to_tables(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    rp = load_bench_script("reproduce")
    results = tmp_path / "results.md"
    assert rp.main(["--scale", "toy", "--out", str(tmp_path / "work"), "--only", "fig2", "fig4",
                    "--results", str(results)]) == 0
    text = results.read_text()
    for name in ("fig2", "fig4"):
        assert f"<!-- reproduce:{name} -->" in text and f"<!-- /reproduce:{name} -->" in text
    assert "| task | target |" in text or "| task |" in text          # the sweep's own table is inline
    assert "synthetic toy data" in text                               # and it says what the toy scale is
    assert len(list((tmp_path / "work" / "fig4" / "results").glob("*.json"))) == 3   # ratios 0, 1 and sim-only


def test_a_reused_data_folder_is_linked_and_only_its_missing_hands_are_generated(tmp_path):
    rp = load_bench_script("reproduce")
    reuse = tmp_path / "old"
    for h in ("ability", "xhand"):
        (reuse / h / "plasticine").mkdir(parents=True)
    (reuse / "allegro" / "push").mkdir(parents=True)  # another task only: not reusable for plasticine
    scale = dict(rp.SCALES["cpu"], reuse_sim=str(reuse), hands=["ability", "xhand", "allegro", "leap"])
    work = tmp_path / "work"
    assert rp.reused_hands(scale) == ["ability", "xhand"]
    fig2_only = rp.data_commands(scale, work, ["fig2"])
    assert len(fig2_only) == 1                      # no measured data for Fig. 2
    gen = fig2_only[0]
    assert str(reuse / "generate_config.yaml") in gen and "hands=[allegro, leap]" in gen
    assert any("real_standin" in c for c in rp.data_commands(scale, work, ["fig2", "fig4"])[-1])
    done = rp.link_reused(scale, work)
    assert len(done) == 2 and (work / "data" / "sim" / "xhand" / "plasticine").is_dir()
    assert not (work / "data" / "sim" / "xhand").resolve().is_relative_to(work)  # a link to the old folder
    assert rp.link_reused(scale, work) == []        # a re-run finds its links
    (work / "data" / "sim" / "xhand").unlink()
    (work / "data" / "sim" / "xhand").mkdir()
    with pytest.raises(SystemExit, match="not a link"):
        rp.link_reused(scale, work)


def test_cpu_scale_sweeps_carry_the_acceptance_recipe(tmp_path):
    rp = load_bench_script("reproduce")
    scale = rp.SCALES["cpu"]
    fig2 = rp.sweep_command("fig2", scale, tmp_path, [], None)
    fig4 = rp.sweep_command("fig4", scale, tmp_path, [], None)
    for cmd in (fig2, fig4):
        assert "hand_points=64" in cmd and "eval_first_frame=3" in cmd and "backend=local" in cmd
        base = next(c for c in cmd if c.startswith("base_overrides="))
        assert "optim.batch_size=8" in base and "cpu_threads=1" in base and "device=auto" not in base
    assert "share_training=true" in fig2 and "share_training=true" not in fig4
    assert "loss.no_correspondence=chamfer" in next(c for c in fig4 if c.startswith("base_overrides="))
    assert "eval_horizons=[10, 25]" in fig4 and "eval_horizons=[5, 10]" in fig2


def test_plots_are_copied_beside_the_results_document_and_embedded(tmp_path):
    rp = load_bench_script("reproduce")
    work = tmp_path / "work"
    (work / "fig2").mkdir(parents=True)
    (work / "fig2" / "scaling_push.png").write_bytes(b"\x89PNG main")
    (work / "fig2" / "scaling_push__rollout10_mse.png").write_bytes(b"\x89PNG other")
    results = tmp_path / "docs" / "results.md"
    lines = rp.plot_lines("fig2", "cpu", work, results)
    copied = tmp_path / "docs" / "figures" / "fig2_cpu_scaling_push.png"
    assert copied.read_bytes() == b"\x89PNG main"                      # the plotted metric's plot, copied
    assert "![fig2: scaling_push](figures/fig2_cpu_scaling_push.png)" in lines   # and embedded by a relative link
    assert not (tmp_path / "docs" / "figures" / "fig2_cpu_scaling_push__rollout10_mse.png").exists()
    assert any("scaling_push__rollout10_mse.png" in x and "![" not in x for x in lines)
    # without a results document: every plot listed by its path, nothing copied
    assert all(x.startswith("Plots: ") for x in rp.plot_lines("fig2", "cpu", work, None) if x)


def _sweep_args(cmd: list[str]) -> list[str]:
    """The arguments of a `python -m crosshand.cli sweep ...` command after the verb."""
    return cmd[cmd.index("sweep") + 1:]


@pytest.mark.parametrize("scale_name", ["toy", "small", "cpu", "paper"])
def test_the_procedural_curve_is_planned_at_every_scale(tmp_path, scale_name, capsys):
    # plan mode only (the sweep's own --dry-run lists the trials; nothing is generated or trained)
    from crosshand.commands.sweep import main as sweep_main

    rp = load_bench_script("reproduce")
    scale, work = rp.SCALES[scale_name], tmp_path / "work"
    for only in (["--only", "procedural"], []):  # asked for, and in the default "all"
        assert rp.main(["--scale", scale_name, "--out", str(work), "--dry-run", *only]) == 0
        lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("procedural: ")]
        assert len(lines) == 2 and "procedural" in lines[0] and " sweep " in lines[1]
    assert not work.exists()  # a dry run makes no folder and no link
    pool = rp.procedural_pool(scale)
    gen = rp.procedural_data_command(scale, work)
    assert all(h in " ".join(gen) for h in pool)
    sweep = rp.sweep_command("procedural", scale, work, [], None)
    p = scale["procedural"]
    assert sweep_main(_sweep_args(sweep) + ["--dry-run"]) == 0
    n_trials = len(p["targets"]) * len(p["tasks"]) * len(scale["seeds"]) * (len(p["subset_sizes"]) * p["subsets_per_size"] + 2)
    assert capsys.readouterr().out.strip().endswith(f"{n_trials} trials")
    if not scale["synthetic"]:
        assert "procedural/4" not in pool and "procedural/15" not in pool and len(pool) == p["count"]


def test_the_cpu_procedural_sweep_is_the_documented_run(tmp_path):
    # the cpu scale's command resolves to configs/sweeps/procedural_scaling.yaml (docs/results.md,
    # "Beyond the paper"), but for where it writes and reads and the Ray reservation a local sweep ignores
    import dataclasses

    from crosshand.learn.sweep.trials import load_sweep_config

    rp = load_bench_script("reproduce")
    args = _sweep_args(rp.sweep_command("procedural", rp.SCALES["cpu"], tmp_path, [], None))
    assert args[0] == "--config"
    mine = load_sweep_config(args[1], args[2:])
    documented = load_sweep_config(str(REPO_ROOT / "configs/sweeps/procedural_scaling.yaml"), [])
    assert mine.data_path == str(tmp_path / "data" / "sim_procedural" / "{hand}" / "{task}")
    assert mine.backend == "local"
    skip = {"out_dir", "data_path", "resources"}
    differ = [f.name for f in dataclasses.fields(mine) if f.name not in skip
              and getattr(mine, f.name) != getattr(documented, f.name)]
    assert differ == []


def test_procedural_hands_are_linked_beside_the_robot_hands(tmp_path):
    rp = load_bench_script("reproduce")
    scale = dict(rp.SCALES["cpu"], procedural=dict(rp.SCALES["cpu"]["procedural"], count=2))
    work = tmp_path / "work"
    done = rp.link_procedural(scale, work)
    into = work / "data" / "sim_procedural"
    assert len(done) == 4 + 2
    assert sorted(p.name for p in into.iterdir()) == ["ability", "allegro", "leap", "procedural_0", "procedural_1",
                                                      "xhand"]
    # robot hands point at Fig. 2's data, procedural hands at their own root (folders named as generate names them)
    assert (into / "xhand").resolve() == (work / "data" / "sim" / "xhand").resolve()
    assert (into / "procedural_1").resolve() == (work / "data" / "procedural" / "procedural_1").resolve()
    assert not (work / "data" / "sim").exists()  # nothing is added to data/sim (Fig. 4's sim/*/{task} glob)
    assert rp.link_procedural(scale, work) == []   # a re-run finds its links


def test_the_procedural_section_says_what_was_run(tmp_path):
    rp = load_bench_script("reproduce")
    body = rp.section("procedural", "cpu", rp.SCALES["cpu"], ["crosshand sweep ..."], 12.0, tmp_path)
    assert body.startswith("## Beyond the paper: scaling with procedural hands")
    assert "x = 1, 2, 4, 8, 16 hands, 3 per size" in body and "16 training-only hands (procedural/0, " in body
    assert "hand_points=64" in body and "share_training=true" in body   # Fig. 2's recipe at the cpu scale
    assert "crosshand sweep ..." in body


def test_the_cpu_fig4_has_two_seeds_and_its_section_the_paired_differences(tmp_path):
    import json

    import numpy as np

    rp = load_bench_script("reproduce")
    scale = rp.SCALES["cpu"]
    assert "seeds=[0, 1]" in rp.sweep_command("fig4", scale, tmp_path, [], None)
    assert "seeds=[0]" in rp.sweep_command("fig2", scale, tmp_path, [], None)
    results = tmp_path / "fig4" / "results"
    results.mkdir(parents=True)
    eps = ["e0", "e1", "e2"]
    for ratio, vals in ((0.0, [6.0e-3, 6.2e-3, 5.9e-3]), (1.0, [6.3e-3, 6.4e-3, 6.1e-3])):
        metrics = {m: {"mean": float(np.mean(vals)), "ci95": 1e-4, "n": 3} for m in scale["table_metrics_fig4"]}
        (results / f"r{ratio}.json").write_text(json.dumps({
            "trial": {"id": f"r{ratio}", "kind": "cotrain_ratio", "task": "plasticine", "seed": 0, "ratio": ratio},
            "metrics": metrics, "episode_values": {"episodes": eps, "model": {m: vals for m in metrics}}}))
    body = rp.section("fig4", "cpu", scale, ["crosshand sweep ..."], 1.0, tmp_path)
    assert "seeds [0, 1]" in body and "Paired differences: each trial minus the ratio-0" in body
    # ratio 1 minus ratio 0 per episode: +0.3, +0.2, +0.2 mm -> +0.233 mm, in every column
    assert "| plasticine | 1 | 0 | 1 | 3 | +0.233 ± " in body
