"""Every ``hetmarl reproduce NAME --scale smoke`` end to end: real (tiny) runs, figures, a report."""

import json
import re
from pathlib import Path

import pytest

from hetmarl.analysis.verdicts import verdict_real_like
from hetmarl.cli import main
from hetmarl.errors import HetmarlError
from hetmarl.paper import FIGURES, load_scale, reproduce
from hetmarl.paper.context import Context
from hetmarl.paper.report import write_report
from hetmarl.paper.settings import FIGURE_SCENARIOS


@pytest.mark.parametrize("name", list(FIGURES))
def test_reproduce_smoke(name, tmp_path):
    report = reproduce(name, "smoke", out=tmp_path, workers=2)
    text = report.read_text()
    assert text.startswith("# ") and "`smoke` scale" in text
    assert "| claim | paper | measured | reproduced? | criterion |" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and "n/a (smoke)" in line]
    assert rows, "no claim rows"
    for image in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (report.parent / image).stat().st_size > 5000, image
    assert "Wall time" in text and "Machine" in text and "hetmarl reproduce" in text
    runs = list((tmp_path / "smoke" / "runs").glob("*/*/config.yaml"))
    assert len(runs) >= 2
    # Every report states its scenarios and compares training in frames and gradient steps with the paper's.
    for scenario in FIGURE_SCENARIOS[name]:
        assert f"**`{scenario}`**" in text and f"- `{scenario}`, per iteration: here" in text
    assert "## Settings and departures from the paper" in text and "Departure:" in text
    assert re.search(r"in the paper \(.+\) [0-9 ]+ frames and ~[0-9 ]+ gradient steps", text)
    assert re.search(r"trained to iteration 2 = 200 frames, \d+ gradient steps", text)


def test_report_shows_inconclusive_with_its_reason(tmp_path):
    ctx = Context("fig8-deployment", load_scale("quick"), tmp_path, workers=1, ray=None)
    ctx.claim("Under real-world conditions GPPO fails often", "GPPO 5/10", "gppo 0/10", verdict_real_like(0, 10, 0, 10, 10))
    text = write_report(ctx, wall=1.0).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| Under real-world"))
    assert "| inconclusive — not every ideal run completed (GPPO 0/10)" in row and "| yes |" not in row
    assert "stand-in for a real robot" in text  # the figure's departure is stated even without runs


def test_smoke_scale_reports_no_verdict(tmp_path):
    ctx = Context("fig8-deployment", load_scale("smoke"), tmp_path, workers=1, ray=None)
    ctx.claim("c", "p", "m", verdict_real_like(10, 10, 5, 10, 10))  # would be "yes" at another scale
    row = next(line for line in write_report(ctx, wall=1.0).read_text().splitlines() if line.startswith("| c |"))
    assert "| n/a (smoke) |" in row


def test_reproduce_bad_input(capsys, tmp_path):
    assert main(["reproduce", "fig9", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "fig3-vector-field", "--scale", "huge", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "fig9" in err[0] and "huge" in err[1]


def test_a_copied_scale_file_runs_as_its_own_scale(tmp_path):
    from hetmarl.paper.scales import SCALE_DIR

    mine = tmp_path / "mine.yaml"
    mine.write_text((SCALE_DIR / "smoke.yaml").read_text().replace("episodes: 4", "episodes: 3"))
    scale = load_scale(mine)
    assert (scale.name, scale.episodes, scale.judged, scale.source) == ("mine", 3, False, str(mine))
    mine.write_text((SCALE_DIR / "smoke.yaml").read_text() + "\nepisodez: 3\n")
    with pytest.raises(HetmarlError, match="unknown key 'episodez'"):
        load_scale(mine)


def test_a_report_names_every_config_key_its_scale_sets_beyond_the_iterations(tmp_path):
    from hetmarl.paper.report import scale_overrides
    from hetmarl.paper.scales import SCALE_DIR

    mine = tmp_path / "no_contact_penalty.yaml"
    quick = (SCALE_DIR / "quick.yaml").read_text()
    mine.write_text(quick.replace("give_way: {seeds: [0]}", "give_way: {seeds: [0], set: {env.kwargs.agent_collision_penalty: 0}}"))
    ctx = Context("fig8-deployment", load_scale(mine), tmp_path, workers=1, ray=None)
    assert scale_overrides(ctx, "give_way") == " with the no_contact_penalty scale's overrides `env.kwargs.agent_collision_penalty=0`"
    assert scale_overrides(ctx, "het_mass") == ""  # the quick scale sets nothing but budgets
    smoke = Context("fig8-deployment", load_scale("smoke"), tmp_path, workers=1, ray=None)
    assert "`ppo.batch_size=100`" in scale_overrides(smoke, "give_way") and "train.iterations" not in scale_overrides(smoke, "give_way")


def test_quick_scale_trains_each_scenario_for_the_budget_its_registry_entry_owns():
    from hetmarl.envs import SCENARIOS
    from hetmarl.presets import resolve_config

    quick = load_scale("quick")
    for name, spec in SCENARIOS.items():
        cfg = resolve_config(name, quick.preset, overrides=quick.overrides(name))
        assert cfg.train.iterations == spec.fast["train.iterations"], name


def test_paper_scale_states_the_papers_iterations_and_batches():
    from hetmarl.presets import resolve_config

    paper = load_scale("paper")
    cfg = resolve_config("give_way_paper", paper.preset, overrides=paper.overrides("give_way_paper"))
    assert (cfg.train.iterations, cfg.ppo.batch_size, cfg.ppo.minibatch_size, cfg.ppo.epochs) == (300, 30_000, 2_048, 25)
    assert paper.plan("give_way_paper").seeds == list(range(10))


def test_the_command_line_offers_exactly_the_registered_figures_and_scales():
    from hetmarl.cli import build_parser
    from hetmarl.paper import SCALES
    from hetmarl.paper.scales import SCALE_DIR

    assert set(FIGURES) == set(FIGURE_SCENARIOS)  # the parser takes its choices from settings
    reproduce_parser = build_parser()._subparsers._group_actions[0].choices["reproduce"]
    name = next(a for a in reproduce_parser._actions if a.dest == "name")
    assert list(name.choices) == list(FIGURE_SCENARIOS)
    assert sorted(p.stem for p in SCALE_DIR.glob("*.yaml")) == sorted(SCALES)


def test_reports_show_the_peers_side_by_side_result_of_their_scenarios(tmp_path):
    from hetmarl.paper.peer import SETTINGS, peer_lines, settings_of
    from hetmarl.presets import resolve_config

    def comparison(name: str) -> Path:
        folder = tmp_path / "vs_peer" / name
        folder.mkdir(parents=True)
        rows = ["side,seed,iteration,frames,reward_mean,success,elapsed_s"]
        for seed in (0, 1):
            for i in range(1, 9):
                rows.append(f"hetmarl,{seed},{i},{i * 1000},{6.0 + seed},0.0,{i}")
                rows.append(f"peer,{seed},{i},{i * 1000},{2.0 * i},{0.5 if i > 6 else 0.0},{i}")
        (folder / "curves.csv").write_text("\n".join(rows) + "\n")
        return folder

    report_run = resolve_config("give_way", "fast", overrides=["env.kwargs.agent_collision_penalty=0.0"])
    same, other = comparison("give_way-gppo-fast"), comparison("give_way-hetgppo-fast")
    (same / SETTINGS).write_text(json.dumps(settings_of(report_run)))
    narrow = resolve_config("give_way", "fast", overrides=["model.hidden=48", "model.activation=tanh"])
    (other / SETTINGS).write_text(json.dumps(settings_of(narrow)))
    comparison("give_way-unrecorded")
    (tmp_path / "vs_peer" / "give_way-broken").mkdir()  # no curves.csv: left out
    lines = peer_lines(tmp_path, {"give_way": report_run, "het_mass": resolve_config("het_mass", "fast")})
    assert [line.split("`")[1] for line in lines] == ["give_way-gppo-fast", "give_way-hetgppo-fast", "give_way-unrecorded"]
    assert "(2 seeds, 8 iterations = 0.01 M frames)" in lines[0]
    assert "hetmarl 6.50, BenchMARL 12.00" in lines[0]  # the last 5 iterations: peer 8..16, mean 12
    assert "success hetmarl 0.00, peer 0.20" in lines[0]
    assert "; the settings of this report's runs (" in lines[0]
    differ = lines[1].split("settings that differ: ")[1].split(" ([summary]")[0]
    assert "env.kwargs.agent_collision_penalty -0.1 (this report's runs: 0.0)" in differ
    assert "model.hidden 48 (this report's runs: 128)" in differ
    assert "model.activation tanh (this report's runs: relu)" in differ
    assert "ppo." not in differ  # the same preset
    assert "its settings are not recorded" in lines[2]
    assert peer_lines(tmp_path, {"joint_passage": resolve_config("joint_passage", "fast")}) == []


def test_a_settings_json_from_before_a_compared_key_reads_as_those_runs_trained():
    from hetmarl.paper.peer import differences, settings_of
    from hetmarl.presets import resolve_config

    cfg = resolve_config("give_way", "fast")
    older = settings_of(cfg)
    del older["model.critic"], older["model.policy_init_gain"], older["ppo.time_limit"]  # written before they were compared
    assert differences(older, cfg) == [
        "model.critic shared (this report's runs: separate)",
        "model.policy_init_gain 0.01 (this report's runs: 0.577)",
        "ppo.time_limit bootstrap (this report's runs: terminal)",
    ]
    assert differences(settings_of(cfg), cfg) == []


def test_reports_show_other_presets_on_their_scenarios(tmp_path):
    from hetmarl.paper.preset_comparison import preset_lines

    folder = tmp_path / "presets" / "give_way_paper-hetgppo"
    folder.mkdir(parents=True)
    rows = ["variant,iteration,frames,reward_mean,success,elapsed_s"]
    fast = [0.0, 0.5, 0.95, 0.8, 0.9, 0.92, 0.97]  # 0.8 breaks the first run of three: held at 7
    for i, s in enumerate(fast, 1):
        rows.append(f"fast,{i},{i * 30000},1.0,{s},{i * 6.5}")
    for i in range(1, 4):
        rows.append(f"paper,{i},{i * 60000},1.0,nan,{i * 70.0}")  # no episode ended: never held
    (folder / "curves.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "presets" / "give_way_paper-broken").mkdir()  # no curves.csv: left out
    [line] = preset_lines(tmp_path, ["give_way_paper", "het_mass"])
    assert "fast at iteration 7 (0.21 M frames, 46 s)" in line
    assert "paper not within 3 iterations (0.18 M frames, 210 s)" in line
    assert preset_lines(tmp_path, ["give_way"]) == []


def test_other_presets_without_a_success_signal_show_their_returns(tmp_path):
    from hetmarl.paper.preset_comparison import preset_lines

    folder = tmp_path / "presets" / "het_mass-hetgppo"
    folder.mkdir(parents=True)
    rows = ["variant,iteration,frames,reward_mean,success,elapsed_s"]
    for i in range(1, 6):
        rows.append(f"fast,{i},{i * 12000},{float(i)},nan,{i * 3.0}")  # het_mass has no success
    (folder / "curves.csv").write_text("\n".join(rows) + "\n")
    [line] = preset_lines(tmp_path, ["het_mass"])
    assert "no success signal" in line and "success ≥" not in line
    assert "fast 4.00 at iteration 5 (0.06 M frames, 15 s)" in line  # the mean of iterations 3, 4, 5
