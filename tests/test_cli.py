import json

import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.cli import app

runner = CliRunner()


@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_demo_and_evaluate(tmp_path):
    result = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "--demo.scenes", "2"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "demo" / "trajectories.png").stat().st_size > 10_000
    out = tmp_path / "eval.json"
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "3",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    for key in ("success_rate", "collision_rate", "timeout_rate", "min_human_distance",
                "path_length", "episodes"):
        assert key in report
    assert report["episodes"] == 3 and 0 <= report["success_rate"] <= 1


@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_evaluate_with_the_planar_lidar_agrees_with_pybullet():
    reports = {}
    for lidar in ("pybullet", "planar"):
        result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "8",
                                     "--evaluation.seed", "1001", "--evaluation.lidar", lidar])
        assert result.exit_code == 0, result.output
        reports[lidar] = json.loads(result.output[result.output.index("{"):])
        assert reports[lidar]["lidar"] == lidar
    # The backends differ by ~1e-3 of the range near cube edges, and closed-loop rollouts
    # amplify that, so single episodes may part ways (their statistical agreement over 500
    # scenes is in cards/benchmarks.md); a broken sensor would fail the scenes outright.
    assert min(r["success_rate"] for r in reports.values()) >= 0.75, reports
    assert abs(reports["planar"]["min_human_distance"]
               - reports["pybullet"]["min_human_distance"]) < 0.2, reports
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.lidar", "sonar"])
    assert result.exit_code != 0 and "lidar must be one of" in result.output


def test_evaluate_missing_policy_exits_nonzero(tmp_path):
    result = runner.invoke(app, ["evaluate", str(tmp_path / "nothing")])
    assert result.exit_code == 2
    assert "does not exist" in result.output


@pytest.mark.slow
def test_query_active_end_to_end_from_the_shipped_defaults(tmp_path):
    from enquery.datasets.versions import version_names
    from enquery.queries.dataset import read_labels

    args = ["query", "active", "--out", str(tmp_path / "q"), "--queries.active.queries", "3",
            "--queries.active.rounds", "2", "--queries.scenes", "4",
            "--queries.active.reward-ensemble", "2"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "round 2/2: 3 queries asked" in result.output
    assert len(version_names(tmp_path / "q")) == 2 and len(version_names(tmp_path / "q-labels")) == 2
    labels = read_labels(tmp_path / "q-labels")
    assert labels.queries.version.manifest["select"] == "disagreement" and len(labels.preferences) >= 2
    again = runner.invoke(app, args)  # everything done: nothing new is written
    assert again.exit_code == 0 and len(version_names(tmp_path / "q")) == 2


def test_fast_top_level_help_lists_the_real_commands():
    """``enquery --help`` answers from a static listing (no torch import); it must name every
    command with its real short help."""
    import click
    import typer.main

    from enquery.cli import COMMANDS, load_app, top_level_help

    group = typer.main.get_command(load_app())
    ctx = click.Context(group)
    real = tuple((n, group.get_command(ctx, n).get_short_help_str(limit=80))
                 for n in group.list_commands(ctx))
    assert real == COMMANDS
    assert all(name in top_level_help() for name, _ in real)


def test_each_command_is_found_in_the_module_named_for_it():
    """``enquery COMMAND`` imports only ``MODULE_OF[COMMAND]``: the map must name every command's
    real module."""
    from enquery.cli import COMMANDS, MODULE_OF, load_app

    app = load_app()
    real = {c.name or c.callback.__name__.replace("_", "-"): c.callback.__module__
            for c in app.registered_commands}
    real |= {g.name: g.typer_instance.registered_commands[0].callback.__module__
             for g in app.registered_groups}
    assert {name: f"enquery.cli.{module}" for name, module in MODULE_OF.items()} == real
    assert set(MODULE_OF) == {name for name, _ in COMMANDS}


def test_a_commands_help_loads_no_torch_pybullet_or_gymnasium():
    """Options are built from :mod:`enquery.configs`, which imports no simulator or torch."""
    import subprocess
    import sys

    heavy = ("torch", "pybullet", "gymnasium", "stable_baselines3", "pyarrow", "matplotlib")
    for command in ("align", "pipeline", "train-raw", "study", "record", "label"):
        code = (f"import sys; sys.argv = ['enquery', {command!r}, '--help']; "
                "from enquery.cli import main\ntry:\n    main()\nexcept SystemExit:\n    pass\n"
                f"print('HEAVY', sorted(m for m in {heavy!r} if m in sys.modules))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        assert out.stdout.strip().splitlines()[-1] == "HEAVY []", (command, out.stdout[-300:])


def test_version_and_help_answer_without_loading_torch():
    import subprocess
    import sys

    from enquery import __version__

    code = ("import sys; sys.argv = ['enquery', '--version']; from enquery.cli import main; "
            "main(); print(sorted(m for m in ('torch', 'pybullet') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == [f"enquery {__version__}", "[]"]
    assert CliRunner().invoke(app, ["--version"]).output.strip() == f"enquery {__version__}"


def test_saved_rollouts_are_scored_and_loaded(tmp_path):
    import enquery

    rollouts = tmp_path / "rollouts"
    result = CliRunner().invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "2",
                                      "--save-rollouts", str(rollouts)])
    assert result.exit_code == 0, result.output
    scored = CliRunner().invoke(app, ["score", str(paths.CARDS / "reward_enq_oracle"),
                                      str(rollouts), "--json", str(tmp_path / "s.json")])
    assert scored.exit_code == 0 and "2 episodes" in scored.output, scored.output
    episodes = json.loads((tmp_path / "s.json").read_text())["episodes"]
    trajectories = enquery.load_trajectories(f"{rollouts}@v0001")
    model = enquery.load_reward_model("reward_enq_oracle")
    assert [round(model.trajectory_return(t), 3) for t in trajectories] == pytest.approx(
        [e["return"] for e in episodes], abs=1e-2)


@pytest.mark.parametrize("args", [["align", "--help"], ["--help"]])
def test_a_closed_pipe_ends_help_quietly(args):
    """``enquery align --help | head -1``: the reader has gone before the help is written (here
    before the interpreter has even started); enquery exits 0 and writes nothing to stderr
    (the convention of head and less)."""
    import subprocess
    import sys

    code = f"import sys; sys.argv = ['enquery', *{args!r}]; from enquery.cli import main; main()"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, bufsize=0)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0 and err == "", err
