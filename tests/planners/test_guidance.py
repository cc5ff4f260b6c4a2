"""The geometric guidance law and the `simulate` command."""

import jax
import numpy as np
import pytest

from parafoil_rl.app import cli
from parafoil_rl.evaluation import rollout
from parafoil_rl.planners.guidance import guidance_policy
from parafoil_rl.sim import env

P1 = env.make_params("env1")


def test_policy_is_bounded_and_jittable():
    obs = jax.random.normal(jax.random.PRNGKey(0), (256, env.OBS_SIZE))
    a = np.asarray(jax.jit(jax.vmap(guidance_policy, in_axes=(None, 0)))(None, obs))
    assert a.shape == (256,) and np.all(np.abs(a) <= 1.0) and np.all(np.isfinite(a))


def test_policy_steers_toward_target_and_away_from_walls():
    s = env.state_at(250.0, 250.0, 0.0, P1)  # target (400, 400) on the left
    pol = jax.jit(lambda s: guidance_policy(None, env.observation(s, P1)))
    assert float(pol(s)) > 0
    s = env.state_at(250.0, 250.0, np.pi / 2 + 0.3, P1)  # target on the right
    assert float(pol(s)) < 0
    s = env.state_at(480.0, 250.0, 0.2, P1)  # east edge ahead, heading slightly north: turn left
    assert float(pol(s)) == 1.0


def test_guidance_lands_from_open_starts():
    starts = np.array([[150.0, 150.0, 0.0], [250.0, 250.0, 1.0], [400.0, 130.0, 2.0]], np.float32)
    roll = rollout.to_numpy(rollout.fly(guidance_policy, None, P1, starts))
    assert np.all(roll.outcome == env.LANDED)
    assert np.all(roll.landing_error < 50.0)


def test_simulate_cli_writes_a_plot(tmp_path, capsys):
    rc = cli.main(["simulate", "--scenario", "env1", "--starts", "2", "--seed", "0", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "outcome" in out and out.count("avoidable") >= 2
    pngs = list(tmp_path.glob("*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "argv,msg",
    [
        (["--scenario", "nowhere"], "no such file"),
        (["--starts", "0"], "--starts"),
    ],
)
def test_simulate_cli_bad_input(tmp_path, capsys, argv, msg):
    rc = cli.main(["simulate", "--out", str(tmp_path)] + argv)
    assert rc == 2
    assert msg in capsys.readouterr().err
