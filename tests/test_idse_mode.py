"""IDSE mode: one controller drives the hardware (here the emulator) and the simulation at once; one log."""

import numpy as np
import pytest

from diagrams.scenario import load_scenario
from tests.emulated_arm import CASE_STUDY, GAINS, emulator_for, finish, read_json, start_run


def test_one_controller_command_feeds_both_stations_and_reads_the_hardware():
    from diagrams.idse_mode import build_hardware_run

    run = build_hardware_run(load_scenario(CASE_STUDY, GAINS), bus=None, both=True)
    links = {(dst[0].get_name(), dst[0].get_input_port(dst[1]).get_name()):
             (src[0].get_name(), src[0].get_output_port(src[1]).get_name())
             for dst, src in run.diagram.connection_map().items()}
    assert links[("hardware_station", "arm.command")] == ("controller", "arm.command")
    assert links[("sim_station", "arm.command")] == ("controller", "arm.command")
    for name in ("arm.position_measured", "arm.velocity_estimated"):
        assert links[("controller", name)] == ("hardware_station", name)
    assert not any(src[0] == "sim_station" for src in links.values())  # the simulation feeds nothing back


def test_both_mode_logs_hardware_and_simulation_side_by_side_on_one_time_base(tmp_path):
    from idse.report.logs import read_csv

    emu = emulator_for()
    try:
        code, out, err = finish(start_run(emu, tmp_path, "--both", duration=2.0, overrides=["outputs.plots=true"]))
    finally:
        emu.stop()
    assert code == 0, err
    log = read_csv(tmp_path / "log.csv")
    assert np.allclose(np.diff(log.t), 0.01, atol=1e-9)
    for j in ("joint1", "joint3"):
        hw, sim, ref = log[f"q_{j}"], log[f"sim_q_{j}"], log[f"q_ref_{j}"]
        assert np.all(np.isfinite(hw)) and np.all(np.isfinite(sim))
        assert np.degrees(np.max(np.abs(hw - sim))) < 2.0  # both track the same commands
        assert np.degrees(np.max(np.abs(sim - ref))) < 2.0
    # The simulation brings what the hardware lacks: the base pose (NaN on the hardware without a camera).
    assert np.all(np.isnan(log["base_yaw"])) and np.all(np.isfinite(log["sim_base_yaw"]))
    assert not np.allclose(log["q_joint3"], log["sim_q_joint3"])  # two series, not one copied
    summary = read_json(tmp_path / "summary.json")
    assert summary["mode"] == "both" and "simulation" in summary
    assert (tmp_path / "hardware_vs_simulation.png").stat().st_size > 10_000


@pytest.mark.slow
def test_idse_emulate_and_idse_hardware_run_both_give_a_side_by_side_run_folder(tmp_path):
    # The whole case study as a user runs it: `idse emulate` in one process, `idse hardware run --both` in another.
    import os
    import signal
    import subprocess

    from idse.report.logs import read_csv
    from tests.conftest import IDSE, REPO

    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    emu = subprocess.Popen([str(IDSE), "emulate", CASE_STUDY], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=REPO, env=env)
    try:
        bus = emu.stdout.readline().split()[0]
        imu = emu.stdout.readline().split()[1]
        proc = subprocess.run([str(IDSE), "hardware", "run", CASE_STUDY, "--port", bus, "--imu-port", imu, "--both",
                               "--out", str(tmp_path), "--quiet"], capture_output=True, text=True, cwd=REPO,
                              env=env, timeout=300)
    finally:
        emu.send_signal(signal.SIGINT)
        emu.wait(timeout=30)
    assert proc.returncode == 0, proc.stderr
    log = read_csv(tmp_path / "log.csv")
    assert log.t[-1] > 16.9  # the full case study: 15 s of motion and 2 s of settling
    for j in ("joint1", "joint3"):
        assert np.degrees(np.sqrt(np.mean((log[f"q_{j}"] - log[f"q_ref_{j}"]) ** 2))) < 1.0
        assert np.degrees(np.sqrt(np.mean((log[f"sim_q_{j}"] - log[f"q_ref_{j}"]) ** 2))) < 1.0
    assert {"hardware_vs_simulation.png", "fig11_joint1.png", "replay.html"} <= {p.name for p in tmp_path.iterdir()}
