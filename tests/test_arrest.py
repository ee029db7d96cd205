"""Shear arrest as a measured state (issue 19 section 1): a candidate window is confirmed by
further windows (arrested) or flows again (a slow episode, logged, the run goes on)."""

import gymnasium as gym
import numpy as np
import pytest

import fcn_env  # noqa: F401  (registers the env)
from fcn_env import ConfigError, SimConfig, Simulator
from fcn_env.arrest import ArrestMonitor

# a dense, very frictional, tiny packing under a large stress: arrests at gamma ~ 0.017
ARRESTS = dict(n_particles=40, phi=0.83, stress=1000.0, mu_s=10.0, mu_r=10.0, jam_strain=1e-3,
               seed=0)
# N = 64, phi = 0.76: eta_r fluctuates around 100-300; with the threshold at eta_r = 600 over
# short windows this start has two slow episodes (gamma ~ 0.77 and 0.82) that flow again,
# then arrests at gamma ~ 0.85
EPISODES = dict(n_particles=64, phi=0.76, stress=10.0, jam_rate=1.0 / 600, jam_strain=0.004,
                seed=0)


def test_monitor_classifies_windows():
    m = ArrestMonitor(confirm_windows=2)
    assert m.close_window(0.1, 1.0, 0.05, below=False) == "flowing"
    assert m.close_window(0.2, 2.0, 1e-3, below=True) == "candidate"
    assert m.close_window(0.201, 3.0, 1e-4, below=True) == "confirming"
    assert m.close_window(0.3, 4.0, 0.1, below=False) == "resumed"
    (e,) = m.episodes
    assert (e.start_strain, e.end_strain, e.windows_below, e.min_window_strain) == \
        (0.2, 0.3, 2, 1e-4) and not e.confirmed
    assert m.close_window(0.4, 5.0, 1e-3, below=True) == "candidate"
    assert m.close_window(0.4, 6.0, 1e-6, below=True) == "confirming"
    assert m.close_window(0.4, 7.0, 1e-9, below=True) == "arrested"
    assert m.arrested and m.arrest_strain == 0.4
    assert m.summary()["strain_at_arrest"] == 0.4
    assert m.close_window(0.4, 8.0, 1e-12, below=True) == "still_arrested"
    # the criterion alone: the first candidate counts
    m0 = ArrestMonitor(confirm_windows=0)
    assert m0.close_window(0.2, 2.0, 1e-3, below=True) == "arrested"


def test_dense_frictional_packing_is_classified_arrested_and_the_creep_dies_out():
    sim = Simulator(SimConfig(**ARRESTS))
    r = sim.advance(strain=1.0)
    a = r["arrest"]
    assert r["jammed"] and a["state"] == "arrested" and a["n_resumed_episodes"] == 0
    assert r["strain"] < 0.1 and a["strain_at_arrest"] == pytest.approx(r["strain"], abs=1e-6)
    # candidate + 3 confirmation windows; each strain increment below the threshold's
    # jam_strain, and the creep after the candidate is orders of magnitude below it
    w = np.abs(a["window_strains"])
    assert len(w) == 4 and np.all(w < ARRESTS["jam_strain"])
    assert w[1:].max() < 1e-3 * w[0]


def test_slow_episode_resumes_and_is_logged_where_the_criterion_alone_stops():
    alone = Simulator(SimConfig(**EPISODES, jam_confirm_windows=0))
    r0 = alone.advance(strain=1.0)
    assert r0["jammed"]
    first_candidate = r0["arrest"]["strain_at_arrest"]
    sim = Simulator(SimConfig(**EPISODES))
    r = sim.advance(strain=1.0)
    eps = r["arrest"]["resumed_episodes"]
    assert r["arrest"]["n_resumed_episodes"] == len(eps) >= 1
    # the first episode is where the criterion alone declared the sample jammed; it flowed on
    assert eps[0]["start_strain"] == pytest.approx(first_candidate, rel=1e-12)
    assert eps[0]["end_strain"] > eps[0]["start_strain"] and not eps[0]["confirmed"]
    assert r["strain"] > eps[-1]["end_strain"] > first_candidate


def test_classification_survives_a_checkpoint_mid_confirmation(tmp_path):
    """A candidate being confirmed when the goal is reached carries over (to the next call and
    through a checkpoint): both continuations end in the same state at the same strain."""
    sim = Simulator(SimConfig(**ARRESTS))
    while sim.arrest.state != "candidate":
        sim.step()
    sim.save(tmp_path / "c.h5")
    back = Simulator.load(tmp_path / "c.h5")
    assert back.arrest.state == "candidate" and back.arrest == sim.arrest
    ra, rb = sim.advance(strain=1.0), back.advance(strain=1.0)
    assert ra["jammed"] and rb["jammed"] and ra["strain"] == rb["strain"]
    assert ra["arrest"] == rb["arrest"]


def test_env_terminates_on_arrest_only():
    # packing 3 of this scene, advanced in env steps of 0.02: a slow episode resumes at
    # gamma ~ 0.6-0.9, then the sample arrests near gamma = 1
    env = gym.make("fcn_env/ShearSuspension-v0", strain_per_step=0.02, **EPISODES)
    env.reset(seed=0, options={"packing_seed": 3})
    resumed = 0
    term = False
    for _ in range(60):
        _, _, term, trunc, info = env.step(np.array([EPISODES["stress"]], np.float32))
        resumed += info["n_resumed_episodes"]
        if term:
            break
        assert info["arrest_state"] in ("flowing", "candidate")
    assert resumed >= 1  # slow episodes did not end the episode
    assert term and info["jammed"] and info["arrest_state"] == "arrested"


@pytest.mark.parametrize("bad", [-1, 1.5, True, 10_000, "3"])
def test_bad_confirmation_count_is_refused(bad):
    with pytest.raises(ConfigError, match="jam_confirm_windows"):
        SimConfig(jam_confirm_windows=bad)


# --------------------------------------------------------------------------- cached data
def test_cache_keys_ignore_the_confirmation_and_stale_jammed_runs_are_resampled(tmp_path,
                                                                                monkeypatch):
    """jam_confirm_windows does not enter cache keys (flowing runs are the same data under any
    confirmation), but a cached run that shear-jammed under another confirmation rule is
    sampled again: its start might have flowed on."""
    from fcn_gnn.io import read_run
    from fcn_gnn.sample import ensure_dataset, sampling_key

    cfg = SimConfig(n_particles=16, phi=0.6, stress=10.0)
    old = cfg.replace(jam_confirm_windows=0)
    kw = dict(warmup_strain=0.02, frame_interval=0.01, rheology_interval=0.01)
    assert sampling_key(cfg, "steady", 3, **kw) == sampling_key(old, "steady", 3, **kw)
    # a flowing run sampled under the criterion alone is reused as it is
    (p,) = ensure_dataset(old, "steady", 3, [0], tmp_path, progress=False, **kw)
    mtime = p.stat().st_mtime_ns
    (q,) = ensure_dataset(cfg, "steady", 3, [0], tmp_path, progress=False, **kw)
    assert q == p and p.stat().st_mtime_ns == mtime
    # a run flagged jammed under the criterion alone is sampled again under confirmation
    real = Simulator.advance

    def jams(self, **k):
        out = real(self, **k)
        self.jammed = True
        return {**out, "jammed": True}

    monkeypatch.setattr(Simulator, "advance", jams)
    (j,) = ensure_dataset(old, "steady", 3, [1], tmp_path, progress=False, **kw)
    assert read_run(j).attrs["meta"]["jammed"] is True
    monkeypatch.setattr(Simulator, "advance", real)
    (j2,) = ensure_dataset(cfg, "steady", 3, [1], tmp_path, progress=False, **kw)
    run = read_run(j2)
    assert j2 == j and not run.attrs["meta"]["jammed"] and len(run.frames) == 3
    assert run.config.jam_confirm_windows == 3
