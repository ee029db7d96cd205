"""`python -m fcn_env`: the simulator's command line."""

import subprocess
import sys

import numpy as np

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
            "--checkpoint", "ck2.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # the resumed run continued the checkpoint: its state is the in-process continuation
    # (load, advance 0.02, observe as the command line does), bit for bit, at strain 0.06
    want = Simulator.load(tmp_path / "ck.h5")
    want.advance(strain=0.02)
    want.observe()
    got = Simulator.load(tmp_path / "ck2.h5")
    assert abs(got.strain - 0.06) < 1e-9
    assert (got.strain, got.time, got.steps) == (want.strain, want.time, want.steps)
    for name in ("positions", "angles", "xi", "psi"):
        np.testing.assert_array_equal(getattr(got.state, name), getattr(want.state, name),
                                      err_msg=name)
    assert "   0.060 " in r.stdout  # the reported strain counts from the checkpoint's


def test_cli_bad_input_is_named(tmp_path):
    r = run("--phi", "0.95", cwd=tmp_path)
    assert r.returncode == 2 and "SimConfig.phi=0.95" in r.stderr
    r = run("--set", "mu_ss=1", cwd=tmp_path)
    assert r.returncode == 2 and "mu_ss" in r.stderr
