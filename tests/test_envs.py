"""The Gymnasium environments: the checker, seeded resets, the vector environment against a
loop of single ones, the physics against the engine's, and the controllers as policies."""

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import underact as ua  # noqa: E402
import underact.envs as ue  # noqa: E402
from tests.conftest import ENGINE_PATHS  # noqa: E402
from underact.controllers.files import make_controller  # noqa: E402
from underact.errors import ConfigError  # noqa: E402


@pytest.mark.parametrize("env_id", list(ue.ENV_IDS))
def test_check_env_passes(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == ue.core.EPISODE_STEPS


def test_seeded_resets_repeat_and_differ():
    env = gym.make("underact/RotaryPendulum-v0")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0
    assert np.all(np.abs(a) <= 0.1) and abs(a[2]) > 0
    up, _ = gym.make("underact/RotaryPendulumSwingUp-v0").reset(seed=11)
    assert abs(abs(up[2]) - math.pi) < 0.1  # hanging, wrapped into (-pi, pi]


def test_one_step_is_the_engines_physics():
    """A step of the environment from x0 under a constant action is the engine's run of the
    same plant bit for bit (the same run loop and rhs hook), and SciPy's under an action."""
    from scipy.integrate import solve_ivp

    from underact.registry import plant_for

    env = gym.make("underact/RotaryPendulum-v0").unwrapped
    x0 = np.array([0.1, -0.3, 0.05, 0.2])
    env.reset(seed=0, options={"x0": x0})
    nominal = env.batch.nominal
    env.step(np.array([0.0]))
    ref = ua.simulate([nominal], None, x0, t_final=env.batch.period, dt=env.batch.dt).run(0)
    np.testing.assert_array_equal(env.batch.X[0], ref.x[-1])  # the one loop: bit for bit
    env.reset(seed=0, options={"x0": x0})
    env.step(np.array([0.03]))
    model = plant_for(nominal)
    sol = solve_ivp(lambda t, x: model.dynamics(t, x, 0.03), (0, env.batch.period), x0,
                    method="DOP853", rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(env.batch.X[0], sol.y[:, -1], atol=1e-10)
    assert np.abs(sol.y[:, -1] - x0).max() > 1e-4  # the action moved it


@pytest.mark.engine_path  # bit for bit on one path: .ci/run repeats it on each
@pytest.mark.parametrize("lanes", ENGINE_PATHS)
def test_vector_env_equals_a_loop_of_single_ones(lanes):
    """On one engine path a sub-environment is the single environment bit for bit, whatever
    the other rows of its block do (on a lane path a single one is a block of one row)."""
    n = 6
    venv = gym.make_vec("underact/CartPole-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        lanes=lanes)
    assert venv.unwrapped.batch.engine.width == lanes
    envs = [gym.make("underact/CartPole-v0", lanes=lanes) for _ in range(n)]
    obs, _ = venv.reset(seed=5)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=5 + i)[0]
                                                 for i, e in enumerate(envs)]))
    rng = np.random.default_rng(0)
    pending = np.zeros(n, dtype=bool)  # the single env ended: reset it when the vector one does
    ended = 0
    for _ in range(400):
        a = rng.uniform(-8, 8, size=(n, 1))
        o, r, te, tr, _ = venv.step(a)
        for i, e in enumerate(envs):
            if pending[i]:
                oi, _ = e.reset()
                ri, tei, tri = 0.0, False, False
                pending[i] = False
            else:
                oi, ri, tei, tri, _ = e.step(a[i])
                if tei or tri:
                    pending[i] = True
                    ended += 1
            np.testing.assert_array_equal(o[i], oi)
            assert (r[i], te[i], tr[i]) == (ri, tei, tri)
    assert ended >= 2  # the random actions drop the pole: autoreset was exercised


@pytest.mark.parametrize("env_id", ["underact/RotaryPendulum-v0", "underact/CartPole-v0",
                                    "underact/InertiaWheel-v0"])
def test_the_tuned_controller_balances_each_balance_env(env_id):
    env = gym.make(env_id)
    b = env.unwrapped.batch
    policy = ue.ControllerPolicy(make_controller("tuned", b.plant, b.nominal), env)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        steps, total = 0, 0.0
        while True:
            obs, r, term, trunc, info = env.step(policy(obs))
            steps, total = steps + 1, total + r
            if term or trunc:
                break
        assert trunc and not term and steps == ue.core.EPISODE_STEPS
        assert np.abs(info["state"][[0, 2]]).max() < 1e-3
        assert total > 0.99 * steps


def test_hardware_options_on_the_qube():
    """Volts through the motor, encoders and filters, the rigid plant with damping: the
    `hardware` design holds the pendulum; the tuned one limit-cycles, as hardware-check
    finds; a one-step delay and noise are accepted."""
    env = gym.make("underact/RotaryPendulum-v0", motor=True, sensors=True, damping=True,
                   model="rigid")
    assert env.action_space.high[0] == 10.0
    nominal = ua.plant_params("qube-servo-2")
    tail = {}
    for name in ("hardware", "tuned"):
        policy = ue.ControllerPolicy(make_controller(name, "qube-servo-2", nominal), env)
        obs, _ = env.reset(seed=1)
        qu = []
        for k in range(ue.core.EPISODE_STEPS):
            obs, r, term, trunc, info = env.step(policy(obs))
            assert not term
            if k >= ue.core.EPISODE_STEPS - 500:
                qu.append(abs(info["state"][2]))
        tail[name] = max(qu)
    assert tail["hardware"] < 0.01 < tail["tuned"]
    noisy = gym.make("underact/RotaryPendulum-v0", motor=True, sensors=True, noise_std=1e-3,
                     delay=1)
    o1, _ = noisy.reset(seed=2)
    o2, _ = noisy.reset(seed=2)
    np.testing.assert_array_equal(o1, o2)


def test_bad_options_name_the_field():
    with pytest.raises(ConfigError, match="task"):
        gym.make("underact/RotaryPendulum-v0", task="juggle")
    with pytest.raises(ConfigError, match="control_rate"):
        gym.make("underact/RotaryPendulum-v0", control_rate=333.0)
    with pytest.raises(ConfigError, match="delay"):
        gym.make("underact/RotaryPendulum-v0", delay=2)
    with pytest.raises(ConfigError, match="lanes: must be None"):
        gym.make("underact/RotaryPendulum-v0", lanes=3)
    with pytest.raises(ConfigError, match="motor, sensors"):
        gym.make("underact/InertiaWheel-v0", motor=True)
    with pytest.raises(ConfigError, match="noise_std"):
        gym.make("underact/RotaryPendulum-v0", noise_std=1e-3)
    env = gym.make("underact/RotaryPendulum-v0")
    with pytest.raises(ConfigError, match="x0"):
        env.reset(options={"x0": [0.0, 0.0]})


def test_a_run_that_stops_being_finite_terminates_at_its_last_good_state():
    """The engine's loop ends a run whose state stops being finite and keeps the last good
    state; the environment terminates there instead of stepping on from inf."""
    env = gym.make("underact/CartPole-v0").unwrapped
    x0 = np.array([0.0, 1e300, 0.1, 1e300])  # finite, but its step overflows
    env.reset(seed=0, options={"x0": x0})
    obs, _, terminated, _, info = env.step(np.array([0.0]))
    assert terminated
    np.testing.assert_array_equal(info["state"], x0)  # the last good state, not inf
    assert np.all(np.isfinite(obs))
