"""The stub's world: estimator noise with the stated spread and correlation, estimator
resets that jump the reported position (and a hold that does not fly them), wind that
pushes a hovering vehicle while PX4's velocity loop pushes back; all seeded, all off
unless asked for, all on the command line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_stub import cli
from sitl_stub.dynamics import Fleet
from sitl_stub.environment import Environment, EnvironmentSpec, Noise, Resets, Wind, parse_model
from sitl_stub.server import StubConfig
from swarm_ctl import mission as mission_model

DT = 0.05


def _series(env: Environment, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps, n, 2) position and velocity errors, one row per step."""
    pos, vel = [], []
    for k in range(steps):
        env.step((k + 1) * DT, DT)
        pos.append(env.pos_err[:, :2].copy())
        vel.append(env.vel_err[:, :2].copy())
    return np.array(pos), np.array(vel)


def _autocorrelation(x: np.ndarray, lag: int) -> float:
    """Correlation of a (steps, n, 2) series with itself ``lag`` steps later."""
    a, b = x[:-lag].ravel(), x[lag:].ravel()
    return float(np.mean(a * b) / np.sqrt(np.mean(a * a) * np.mean(b * b)))


def test_noise_has_the_stated_spread_and_correlation_time() -> None:
    """1σ per horizontal axis as given, and correlation e^-1 one correlation time later
    (first-order Gauss-Markov); altitude and vertical speed stay exact."""
    noise = Noise(pos=0.3, vel=0.1, tau=5.0, vel_tau=1.0)
    env = Environment(EnvironmentSpec(noise=noise), 400, seed=3)
    pos, vel = _series(env, 1200)  # 60 s of 400 vehicles
    assert pos.std() == pytest.approx(0.3, rel=0.05)
    assert vel.std() == pytest.approx(0.1, rel=0.05)
    assert _autocorrelation(pos, round(5.0 / DT)) == pytest.approx(math.exp(-1), abs=0.05)
    assert _autocorrelation(vel, round(1.0 / DT)) == pytest.approx(math.exp(-1), abs=0.05)
    assert _autocorrelation(pos, 1) > 0.98  # correlated in time, not white
    assert not env.pos_err[:, 2].any() and not env.vel_err[:, 2].any()


def test_the_noise_is_seeded() -> None:
    spec = EnvironmentSpec(noise=Noise(), wind=Wind(speed=3.0))
    runs = [_series(Environment(spec, 5, seed), 50)[0] for seed in (7, 7, 8)]
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])


def test_resets_jump_by_their_size_at_their_rate() -> None:
    """Poisson resets, mean interval ``every`` per vehicle, each a jump of ``size`` m,
    counted per vehicle as PX4's xy_reset_counter."""
    env = Environment(EnvironmentSpec(resets=Resets(every=20.0, size=2.0)), 200, seed=1)
    before = []
    for k in range(2000):  # 100 s
        before.append(env.pos_err[:, :2].copy())
        env.step((k + 1) * DT, DT)
    expected = 200 * 100.0 / 20.0
    assert len(env.resets) == pytest.approx(expected, rel=0.15)
    assert int(env.reset_count.sum()) == len(env.resets)
    for _t, _i, dn, de in env.resets:
        assert math.hypot(dn, de) == pytest.approx(2.0)
    assert env.report()["resets"][0]["delta_ned"] == [
        round(env.resets[0][2], 3),
        round(env.resets[0][3], 3),
    ]


def _hovering(env: Environment | None, hold: bool) -> Fleet:
    """One vehicle armed 10 m up: holding a position (PX4's hold) or a zero velocity
    (an offboard velocity setpoint)."""
    fleet = Fleet(1, env=env)
    fleet.armed[:] = True
    fleet.pos[:] = (0.0, 0.0, -10.0)
    if hold:
        fleet.g_pos[:] = (0.0, 0.0, -10.0)
    return fleet


def test_a_reset_jumps_the_report_and_a_hold_does_not_fly_it() -> None:
    """The estimate (what telemetry carries) jumps by the reset; the hold's setpoint moves
    with it (PX4's flight tasks), so the vehicle does not fly the jump (it only follows
    the estimate's error as that decays again, over the correlation time)."""
    env = Environment(EnvironmentSpec(resets=Resets(every=2.0, size=2.0)), 1, seed=4)
    fleet = _hovering(env, hold=True)
    reported, truth = [], []
    for _ in range(400):
        fleet.step(0.01)
        reported.append(fleet.snapshot(fleet.now).pos[0][:2])
        truth.append(fleet.pos[0, :2].copy())
    assert env.reset_count[0] >= 1
    jumps = np.hypot(*np.diff(np.array(reported), axis=0).T)
    moved = np.hypot(*np.diff(np.array(truth), axis=0).T)
    first = int(np.argmax(jumps > 1.0))
    assert jumps[first] == pytest.approx(2.0, abs=0.05)  # one sample to the next
    assert moved[first : first + 10].max() < 0.01  # the vehicle stays where it was
    assert moved.max() < 0.05


def test_wind_pushes_a_hovering_vehicle_and_the_velocity_loop_fights_it() -> None:
    """5 m/s toward north-east: the vehicle on a zero velocity setpoint is blown off by
    metres, then PX4's velocity integrator stops it (without it, it drifts for ever at
    drag·w·τ/(1 + drag·τ)); in a position hold it returns to its point."""
    wind = Wind(speed=5.0, toward=45.0, gust=0.0)
    drifting = _hovering(Environment(EnvironmentSpec(wind=wind), 1), hold=False)
    drifting.vel_i_gain = 0.0
    fought = _hovering(Environment(EnvironmentSpec(wind=wind), 1), hold=False)
    held = _hovering(Environment(EnvironmentSpec(wind=wind), 1), hold=True)
    pushed = 0.0
    for _ in range(3000):  # 30 s
        for fleet in (drifting, fought, held):
            fleet.step(0.01)
        pushed = max(pushed, float(np.hypot(*fought.pos[0, :2])))
    drag, tau = wind.drag, fought.tau
    assert np.hypot(*drifting.vel[0, :2]) == pytest.approx(drag * 5.0 * tau / (1 + drag * tau))
    assert pushed > 1.0
    assert np.hypot(*fought.vel[0, :2]) < 0.01
    north, east = fought.pos[0, :2]
    assert north == pytest.approx(east) and north > 0  # downwind, toward 45°
    assert np.hypot(*held.pos[0, :2]) < 0.02
    assert fought.pos[0, 2] == -10.0  # horizontal wind only


def test_wind_does_not_move_a_vehicle_on_the_ground() -> None:
    fleet = Fleet(1, env=Environment(EnvironmentSpec(wind=Wind(speed=10.0)), 1))
    fleet.armed[:] = True
    for _ in range(200):
        fleet.step(0.01)
    assert not fleet.pos.any() and not fleet.vel.any()


def test_everything_is_off_by_default() -> None:
    assert StubConfig().environment.quiet
    args = cli._parser().parse_args(["--vehicles", "2"])
    assert cli.config_from_args(args).environment == EnvironmentSpec()


def test_flags_set_the_models() -> None:
    flags = ["--noise", "0.5", "--ekf-resets", "every=30", "--wind", "speed=4,toward=90"]
    args = cli._parser().parse_args(["--vehicles", "2", *flags])
    spec = cli.config_from_args(args).environment
    assert spec.noise == Noise(pos=0.5)
    assert spec.resets == Resets(every=30.0)
    assert spec.wind == Wind(speed=4.0, toward=90.0)


@pytest.mark.parametrize(
    ("flag", "text", "message"),
    [
        ("--noise", "pos=-1", "pos=-1 must be >= 0"),
        ("--noise", "sigma=1", "'sigma' is not one of pos, vel, tau, vel_tau"),
        ("--wind", "speed=4,2", "'2': write KEY=VALUE (speed, toward, gust, gust_tau, drag)"),
        ("--ekf-resets", "every=0", "every=0 must be > 0"),
        ("--wind", "speed=fast", "speed='fast' is not a number"),
    ],
)
def test_bad_flags_say_what_is_wrong(
    capsys: pytest.CaptureFixture[str], flag: str, text: str, message: str
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli._parser().parse_args(["--vehicles", "1", flag, text])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith(message) and flag in err


def test_the_stub_defaults_are_the_missions() -> None:
    """The stub shares no code with the controller, so the models' defaults are written
    twice; ``fly`` passes every number, and this keeps the two sets equal."""
    noise, resets, wind = (
        mission_model.Noise(),
        mission_model.EkfResets(),
        mission_model.Wind(),
    )
    assert Noise() == Noise(noise.position, noise.velocity, noise.correlation_time,
                            noise.velocity_correlation_time)  # fmt: skip
    assert Resets() == Resets(resets.interval, resets.size)
    assert Wind() == Wind(wind.speed, math.degrees(wind.direction), wind.gust, wind.gust_time,
                          wind.drag)  # fmt: skip


def test_a_mission_passes_its_models_as_flags() -> None:
    """``fly`` hands the stub the mission's settings as the stub's own flags."""
    sim = mission_model.Simulation(
        lag=0.25,
        noise=mission_model.Noise(position=0.4),
        ekf_resets=mission_model.EkfResets(interval=60.0),
        wind=mission_model.Wind(speed=3.0, direction="90deg"),  # type: ignore[arg-type]
    )
    args = cli._parser().parse_args(["--vehicles", "1", *sim.stub_args()])
    spec = cli.config_from_args(args).environment
    assert spec.noise == Noise(pos=0.4)
    assert spec.resets == Resets(every=60.0)
    assert spec.wind == Wind(speed=3.0, toward=pytest.approx(90.0))  # type: ignore[arg-type]
    assert parse_model(Wind, "3") == Wind(speed=3.0)
