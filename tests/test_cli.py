"""`python -m fcn_env`: the simulator's command line."""

import subprocess
import sys

from fcn_env import Simulator


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fcn_env", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_cli_shears_reports_and_saves(tmp_path):
    r = run("--n", "60", "--phi", "0.72", "--strain", "0.04", "--interval", "0.02",
            "--out", "fcn.png", "--checkpoint", "ck.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "eta_r" in r.stdout and "second half" in r.stdout
    assert (tmp_path / "fcn.png").stat().st_size > 1000
    sim = Simulator.load(tmp_path / "ck.h5")
    assert abs(sim.strain - 0.04) < 1e-9
    r = run("--resume", "ck.h5", "--strain", "0.02", "--interval", "0.02", "--out", "",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_cli_bad_input_is_named(tmp_path):
    r = run("--phi", "0.95", cwd=tmp_path)
    assert r.returncode == 2 and "SimConfig.phi=0.95" in r.stderr
    r = run("--set", "mu_ss=1", cwd=tmp_path)
    assert r.returncode == 2 and "mu_ss" in r.stderr
