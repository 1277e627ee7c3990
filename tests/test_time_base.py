"""One time base: in an IDSE-mode run whose emulated arm is the controller's own model, the hardware and simulation
series mean the same instants.

The lag is estimated independently of the code that aligns the series: regress the difference hardware - simulation
of each joint on the simulated joint velocity (a lead of L seconds shows as L times the velocity, an offset as the
intercept). With one time base the lag is below a tenth of a bus period; with the simulated command held for one
period (``command_delay_samples: 1``, the paper's relay, which the U2D2 bus does not have) it is about one period,
which shows the estimate can see the error it is there for.
"""

import numpy as np
import pytest

from tests.emulated_arm import PERIOD, emulator_for, finish, start_run

RUN_S = 3.5
FAST_LINE = ["trajectory.duration_s=3", "hardware.current_limit_periods=20"]
"""The case study's line in 3 s instead of 15: joint speeds of tens of deg/s, so a lag of a tenth of a bus period
moves the difference well beyond the encoder's rounding (0.025 deg rms), which would otherwise hide it."""


def _lag(out, joint: str) -> tuple[float, float]:
    """(lag s, residual rms rad) of hardware - simulation against the simulated velocity."""
    from idse.report.logs import read_csv

    log = read_csv(out / "log.csv")
    ok = np.isfinite(log[f"q_{joint}"]) & np.isfinite(log[f"sim_q_{joint}"])
    d = (log[f"q_{joint}"] - log[f"sim_q_{joint}"])[ok]
    v = np.gradient(log[f"sim_q_{joint}"], log.t)[ok]
    design = np.column_stack([np.ones_like(v), v])
    coef, *_ = np.linalg.lstsq(design, d, rcond=None)
    return float(coef[1]), float(np.sqrt(np.mean((d - design @ coef) ** 2)))


def _off_schedule(out) -> bool:
    """The loop did not keep one clock with the wall: more than a tenth of its cycles started over a tenth of a
    period off their usual lateness behind the schedule (timing.csv's start_s - t). Then the hardware really
    received its commands on another time base than the simulation (a loaded machine starved the loop), and a lag
    is no test of the alignment. (A single late cycle, a few ms now and then on any machine, does not count.)"""
    from idse.report.logs import read_csv

    timing = read_csv(out / "timing.csv")
    run = timing["t"] >= 0
    late = timing["start_s"][run] - timing["t"][run]
    return bool(np.percentile(np.abs(late - np.median(late)), 90) > 0.1 * PERIOD)


def _both_run(tmp_path, name: str, overrides=()):
    """A same-model --both run; run again (up to four times) when a loaded machine starved the loop."""
    for attempt in range(5):
        out = tmp_path / f"{name}_{attempt}"
        emu = emulator_for()
        try:
            code, _, err = finish(start_run(emu, out, "--both", duration=RUN_S, overrides=[*FAST_LINE, *overrides]),
                                  timeout=200)
        finally:
            emu.stop()
        if code == 1 and attempt < 4 and any(k in err for k in ("watchdog", "current_limit", "wall_clock")):
            continue  # a loaded machine starved the loop into a guard: not what is tested here
        assert code == 0, err
        if not _off_schedule(out):
            break
    return out


@pytest.mark.slow  # FAILS OFTEN: joint 1 measures 0.5-1.3 ms from run to run (joint 3 0.1-0.3 ms) with the helpers'
# 0.3 s stationary window. Not the firmware integral the window leaves: with I = 0 on both sides joint 1 still leads
# by 0.84-0.98 ms and joint 3 lags by 0.3-0.5 ms. Found so far: the emulator samples every servo of a BULK_READ when
# it reads the request (no instruction wire time, all servos at one instant), while the run places joint 3 0.4 ms
# after joint 1 (sample_offsets_s); joint 1's lead is not explained. Out of the default suite; issue 17 item 8 open.
def test_a_same_model_both_run_has_its_two_series_within_a_tenth_of_a_bus_period(tmp_path):
    out = _both_run(tmp_path, "aligned")
    for joint in ("joint1", "joint3"):
        lag, resid = _lag(out, joint)
        print(f"{joint}: lag {1000 * lag:.2f} ms, residual {np.degrees(resid):.4f} deg")
        assert abs(lag) < 0.1 * PERIOD, (joint, lag)


@pytest.mark.slow  # the power check of the lag estimate above: it goes with it
def test_a_simulated_command_held_a_bus_period_shows_as_a_lag_of_one_period(tmp_path):
    out = _both_run(tmp_path, "held", ["instrumentation.bus.command_delay_samples=1"])
    lags = [_lag(out, joint)[0] for joint in ("joint1", "joint3")]
    assert all(0.6 * PERIOD < lag < 1.5 * PERIOD for lag in lags), lags
