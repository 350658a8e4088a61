"""The public Python API (``hetmarl.__all__``), and the README's example of it, run as written."""

import re
import subprocess
import sys
from pathlib import Path

import torch

import hetmarl
from conftest import ONE_ITERATION, tiny_config

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_example() -> str:
    """The first Python block of the README's "Python" section."""
    section = README.read_text().split("\n## Python\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_example_runs_as_written(tmp_path, monkeypatch, capsys):
    code = readme_example()
    assert len(code.strip().splitlines()) <= 10
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert "reward_mean=" in capsys.readouterr().out
    assert (tmp_path / "runs").is_dir()


def test_every_exported_name_is_there_with_a_docstring():
    assert hetmarl.__all__ == sorted(hetmarl._HOMES)
    package = Path(hetmarl.__file__).parent
    for name in hetmarl.__all__:
        # A submodule of the same name would replace the name on the package once imported.
        assert not (package / f"{name}.py").exists() and not (package / name).is_dir(), name
        assert getattr(hetmarl, name).__doc__, name


def test_importing_hetmarl_imports_no_torch():
    # The robot runtime imports hetmarl.deploy without torch: the package's front door must stay light.
    code = "import sys, hetmarl; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_a_policy_acts_on_vmas_observations_as_on_team_observations(tmp_path):
    result = hetmarl.train(tiny_config("het_mass", "hetgppo", ONE_ITERATION), out=tmp_path / "run", tensorboard=False)
    policy = hetmarl.load_policy(result.run_dir)
    env = hetmarl.TeamEnv(policy.config.env, num_envs=3)
    team_obs = env.reset()
    vmas_obs = env.env.get_from_scenario(True, False, False, False)[0]  # the same state, as VMAS gives it
    team_actions = policy.act(team_obs)
    vmas_actions = policy.act(vmas_obs)
    assert team_actions.shape == (3, env.n_agents, env.act_dim)
    assert len(vmas_actions) == env.n_agents
    for got, want in zip(vmas_actions, env.simulator_actions(team_actions)):
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    sampled = policy.act(team_obs, deterministic=False, generator=torch.Generator().manual_seed(0))
    assert not torch.equal(sampled, team_actions)
    assert float(sampled.abs().max()) <= 1.0  # as executed: the tanh of a tanh_normal policy's sample
    summary = hetmarl.evaluate_policy(policy, episodes=3)
    assert summary.episodes == 3 and summary.reward_mean == hetmarl.evaluate_policy(result.run_dir, episodes=3).reward_mean
