"""ShearSuspensionEnv: Gymnasium API conformance, determinism, vector envs, info, rendering.

Consistency checks (hold by construction) in ``test_observation_and_info_content``: the stress
equals the target that stress control enforces, eta_r = stress / shear rate is its definition,
the labels follow from the contact states.  Validation of the env's rheology against a closed
form: ``test_dilute_pair_has_the_viscosity_of_the_solvent``.
"""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fcn_env
from fcn_env.config import ConfigError
from fcn_env.env import ShearSuspensionEnv
from fcn_env.graph import edge_labels
from fcn_env.render import WRONG_COLOR, draw_fcn

ENV_ID = "fcn_env/ShearSuspension-v0"
SMALL = dict(n_particles=24, phi=0.65, strain_per_step=0.002)
# dense enough for frictional contacts after a little strain
DENSE = dict(n_particles=40, phi=0.78, strain_per_step=0.03)


def _same_obs(a, b):
    for x, y in zip(a, b, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def _red_pixels(img):
    c = np.array([int(WRONG_COLOR[k:k + 2], 16) for k in (1, 3, 5)])
    return int(np.sum(np.all(np.abs(img.astype(int) - c) < 8, axis=-1)))


def test_registered_and_check_env_passes():
    assert ENV_ID in gym.registry
    env = gym.make(ENV_ID, render_mode="rgb_array", **SMALL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # the only acceptable remark: the action is a physical stress, not a [-1, 1] Box
    other = [str(w.message) for w in caught
             if "symmetric and normalized" not in str(w.message)]
    assert other == []
    env.close()


def test_make_from_string_alone():
    env = gym.make("fcn_env:fcn_env/ShearSuspension-v0", **SMALL)
    assert isinstance(env.unwrapped, ShearSuspensionEnv)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space


def test_same_seed_same_observations_different_seed_differs():
    actions = [10.0, 20.0, 5.0]
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, **SMALL)
        obs, info = env.reset(seed=7)
        seq = [(obs, info)]
        for a in actions:
            obs, r, term, trunc, info = env.step(np.array([a], np.float32))
            seq.append((obs, info))
        runs.append(seq)
    for (o1, i1), (o2, i2) in zip(*runs, strict=True):
        _same_obs(o1, o2)
        assert i1["strain"] == i2["strain"] and i1["shear_rate"] == i2["shear_rate"]
        np.testing.assert_array_equal(i1["stress"], i2["stress"])
    env = gym.make(ENV_ID, **SMALL)
    o3, _ = env.reset(seed=8)
    assert not np.array_equal(o3.edges[:, 0].sum(), runs[0][0][0].edges[:, 0].sum())
    # a reset without seed continues the RNG stream: a new packing
    o4, _ = env.reset()
    assert not (o4.edges.shape == o3.edges.shape and np.array_equal(o4.edges, o3.edges))


def test_seed_kwarg_seeds_the_first_reset_only():
    a = gym.make(ENV_ID, seed=11, **SMALL)
    b = gym.make(ENV_ID, **SMALL)
    _same_obs(a.reset()[0], b.reset(seed=11)[0])
    _same_obs(a.reset(seed=4)[0], b.reset(seed=4)[0])


def test_observation_and_info_content():
    env = gym.make(ENV_ID, **DENSE)
    obs, info = env.reset(seed=1)
    for _ in range(2):
        obs, reward, term, trunc, info = env.step(np.array([10.0], np.float32))
    assert obs in env.observation_space
    n = DENSE["n_particles"]
    assert obs.nodes.shape == (n, 1) and obs.nodes.dtype == np.float32
    assert obs.edges.shape[1] == 5 and obs.edge_links.dtype == np.int64
    m2 = len(obs.edge_links)
    for key in ("strain", "time", "shear_rate", "stress", "eta_r", "Z", "Z_mu", "node_labels",
                "edge_labels", "contact_state", "substeps", "jammed", "contact_pairs",
                "contact_states", "normal_forces", "tangential_forces", "target_stress"):
        assert key in info, key
    assert "wall_time" not in info  # opt-in, see the class docstring
    assert info["strain"] == pytest.approx(2 * DENSE["strain_per_step"], rel=1e-6)
    assert info["substeps"] > 0 and reward == 0.0 and not term and not trunc
    assert info["stress"].shape == (2, 2)
    # consistency checks: stress control enforces the target; eta_r = sigma / rate by definition
    assert info["stress"][0, 1] == pytest.approx(10.0, rel=1e-6)
    assert info["target_stress"] == 10.0
    assert info["eta_r"] == pytest.approx(10.0 / info["shear_rate"], rel=1e-9)
    assert info["node_labels"].shape == (n,) and info["node_labels"].dtype == np.int8
    assert info["edge_labels"].shape == (m2,) and info["contact_state"].shape == (m2,)
    # labels consistent with the simulator's contacts, aligned with edge_links
    np.testing.assert_array_equal(
        info["edge_labels"], edge_labels(obs.edge_links, info["contact_pairs"],
                                         info["contact_states"]))
    assert info["edge_labels"].sum() > 0, "expected frictional contacts in the dense system"
    assert info["edge_labels"].sum() == 2 * np.sum(info["contact_states"] >= 2)
    in_fcn = np.zeros(n, bool)
    in_fcn[obs.edge_links[info["edge_labels"] == 1].ravel()] = True
    np.testing.assert_array_equal(in_fcn, info["node_labels"].astype(bool))
    assert info["Z_mu"] == pytest.approx(2 * np.sum(info["contact_states"] >= 2) / n)
    # features: radius first; r of both directions equal; gap option appends h
    np.testing.assert_array_equal(obs.nodes[:, 0], env.unwrapped.sim.state.radii.astype(np.float32))


def test_dilute_pair_has_the_viscosity_of_the_solvent():
    """Validation against a closed form: two disks far apart (no lubrication pair, no contact)
    move with the flow, so the suspension shears at rate = sigma/sigma0 and eta_r = 1
    (1e-12), whatever stress the action imposes (here 20 and 5, not the config's 10)."""
    env = gym.make(ENV_ID, n_particles=2, phi=0.1, stress=10.0, strain_per_step=0.01)
    state = {"positions": [[5.0, 5.0], [25.0, 30.0]], "radii": [1.0, 1.4], "box": (40.0, 40.0)}
    env.reset(seed=0, options={"state": state})
    for k, action in enumerate((20.0, 5.0)):
        _, _, term, trunc, info = env.step(np.array([action], np.float32))
        assert not term and not trunc and len(info["contact_pairs"]) == 0
        assert info["shear_rate"] == pytest.approx(action, rel=1e-12)
        assert info["eta_r"] == pytest.approx(1.0, rel=1e-12)
        assert info["strain"] == pytest.approx(0.01 * (k + 1), rel=1e-9)


def test_feature_options_and_wall_time_info():
    env = gym.make(ENV_ID, node_features="radius+coordination", edge_features="paper+gap",
                   edge_max_gap=0.2, wall_time_info=True, **SMALL)
    obs, info = env.reset(seed=2)
    assert obs.nodes.shape[1] == 2 and obs.edges.shape[1] == 6
    assert obs in env.observation_space
    xi = 2 * obs.edges[:, 5] / (obs.nodes[obs.edge_links[:, 0], 0]
                                + obs.nodes[obs.edge_links[:, 1], 0])
    assert np.all(xi < 0.2 + 1e-6)
    obs, _, _, _, info = env.step(np.array([10.0], np.float32))
    assert info["wall_time"] > 0 and env.unwrapped.last_wall_time == info["wall_time"]


def test_sync_and_async_vector_envs():
    def make():
        return gym.make(ENV_ID, ragged_info="list", **SMALL)

    sync = gym.vector.SyncVectorEnv([make, make])
    asyn = gym.vector.AsyncVectorEnv([make, make], shared_memory=False)
    try:
        os_, is_ = sync.reset(seed=[3, 4])
        oa, ia = asyn.reset(seed=[3, 4])
        assert isinstance(oa, tuple) and len(oa) == 2  # Graph spaces do not batch
        for a, b in zip(os_, oa, strict=True):
            _same_obs(a, b)
        act = np.array([[10.0], [20.0]], np.float32)
        os_, rs, ts, trs, is_ = sync.step(act)
        oa, ra, ta, tra, ia = asyn.step(act)
        for a, b in zip(os_, oa, strict=True):
            _same_obs(a, b)
        np.testing.assert_array_equal(rs, ra)
        np.testing.assert_allclose(ia["strain"], [0.002, 0.002], rtol=1e-6)
        assert ia["node_labels"].shape == (2, SMALL["n_particles"])
        assert ia["edge_labels"].dtype == object and len(ia["edge_labels"]) == 2
        for k in range(2):
            assert len(ia["edge_labels"][k]) == len(oa[k].edge_links)
            assert ia["edge_labels"][k] == is_["edge_labels"][k]
    finally:
        sync.close()
        asyn.close()


def test_action_checks():
    env = gym.make(ENV_ID, **SMALL)
    env.reset(seed=0)
    lo, hi = env.action_space.low[0], env.action_space.high[0]
    assert lo == pytest.approx(1.0) and hi == pytest.approx(100.0)  # stress/10, 10*stress
    with pytest.raises(ValueError, match="outside the action space"):
        env.step(np.array([1e4], np.float32))
    with pytest.raises(ValueError, match="outside the action space"):
        env.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([1.0, 2.0], np.float32))
    clipped = gym.wrappers.ClipAction(env)
    clipped.step(np.array([1e4], np.float32))
    assert env.unwrapped.sim.target_stress == pytest.approx(100.0)


@pytest.mark.parametrize("bad, match", [
    (dict(n_particles=1), "n_particles"),
    (dict(phi=0.95), "phi"),
    (dict(control="rate"), "control"),
])
def test_bad_sim_config_names_the_field(bad, match):
    with pytest.raises(ConfigError, match=match):
        ShearSuspensionEnv(**{**SMALL, **bad})


def test_bad_env_arguments():
    with pytest.raises(TypeError, match="unknown argument.*'phii'"):
        ShearSuspensionEnv(phii=0.5)
    with pytest.raises(ValueError, match="reward='nope'.*allowed"):
        ShearSuspensionEnv(reward="nope", **SMALL)
    with pytest.raises(ValueError, match="strain_per_step"):
        ShearSuspensionEnv(**{**SMALL, "strain_per_step": 0.0})
    with pytest.raises(ValueError, match="stress_low"):
        ShearSuspensionEnv(stress_low=5.0, stress_high=2.0, **SMALL)
    with pytest.raises(ValueError, match="render_mode"):
        ShearSuspensionEnv(render_mode="human", **SMALL)
    with pytest.raises(ValueError, match="edge_features"):
        ShearSuspensionEnv(edge_features="x", **SMALL)


def test_rewards():
    env = gym.make(ENV_ID, reward="target_viscosity", target_eta_r=20.0, **SMALL)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([10.0], np.float32))
    assert r == pytest.approx(-abs(math.log(info["eta_r"] / 20.0)))
    assert r < 0
    seen = []

    def my_reward(env_, action, info_):
        seen.append((float(action[0]), info_["strain"]))
        return 2.5

    env = gym.make(ENV_ID, reward=my_reward, **SMALL)
    env.reset(seed=0)
    _, r, _, _, _ = env.step(np.array([12.0], np.float32))
    assert r == 2.5 and seen[0][0] == pytest.approx(12.0) and seen[0][1] > 0


def test_jam_terminates_and_truncation(monkeypatch):
    env = gym.make(ENV_ID, **SMALL)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    real = sim.advance

    def jammed_advance(**kw):
        out = real(**kw)
        sim.jammed = True
        return {**out, "jammed": True}

    monkeypatch.setattr(sim, "advance", jammed_advance)
    _, _, term, trunc, info = env.step(np.array([10.0], np.float32))
    assert term and not trunc and info["jammed"]
    env2 = gym.make(ENV_ID, terminate_on_jam=False, **SMALL)
    env2.reset(seed=0)
    monkeypatch.setattr(env2.unwrapped.sim, "advance",
                        lambda **kw: {**real(**kw), "jammed": True})
    _, _, term, _, info = env2.step(np.array([10.0], np.float32))
    assert not term and info["jammed"]
    # max_strain truncates; TimeLimit truncates after max_episode_steps
    env3 = gym.make(ENV_ID, max_strain=0.004, **SMALL)
    env3.reset(seed=0)
    assert not env3.step(np.array([10.0], np.float32))[3]
    assert env3.step(np.array([10.0], np.float32))[3]
    env4 = gym.make(ENV_ID, max_episode_steps=2, **SMALL)
    env4.reset(seed=0)
    assert not env4.step(np.array([10.0], np.float32))[3]
    assert env4.step(np.array([10.0], np.float32))[3]


def test_reset_from_checkpoint_and_state(tmp_path):
    env = gym.make(ENV_ID, **SMALL)
    obs0, _ = env.reset(seed=5)
    state0 = env.unwrapped.sim.state
    env.step(np.array([10.0], np.float32))
    ck = tmp_path / "sim.h5"
    env.unwrapped.sim.save(ck)
    obs_a, _, _, _, info_a = env.step(np.array([15.0], np.float32))

    env2 = gym.make(ENV_ID, **SMALL)
    env2.reset(seed=0, options={"checkpoint": ck})
    obs_b, _, _, _, info_b = env2.step(np.array([15.0], np.float32))
    _same_obs(obs_a, obs_b)  # bit-identical continuation
    assert info_a["strain"] == info_b["strain"]

    obs_s, info_s = env2.reset(options={"state": state0})
    _same_obs(obs0, obs_s)
    assert info_s["strain"] == 0.0
    # a sheared state restarts with its strain, so its Lees-Edwards images are the same
    sheared = env.unwrapped.sim.state
    obs_h, info_h = env2.reset(options={"state": sheared})
    assert info_h["strain"] == sheared.strain and env2.unwrapped.sim.shift == sheared.shift
    np.testing.assert_array_equal(obs_h.edge_links, obs_a.edge_links)
    np.testing.assert_array_equal(obs_h.edges, obs_a.edges)
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        env2.reset(options={"checkpoint": tmp_path / "missing.h5"})
    with pytest.raises(ValueError, match="allowed"):
        env2.reset(options={"bogus": 1})
    _, info = env2.reset(seed=1, options={"stress": 30.0})
    assert info["target_stress"] == 30.0


def test_render_rgb_array_with_prediction_overlay():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=200, **DENSE)
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([10.0], np.float32))
    img = env.render()
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8
    assert _red_pixels(img) == 0
    labels = info["node_labels"]
    env.unwrapped.predicted_labels = labels.copy()
    assert _red_pixels(env.render()) == 0  # a perfect prediction marks nothing
    wrong = labels.copy()
    wrong[:3] ^= 1
    env.unwrapped.predicted_labels = wrong
    assert _red_pixels(env.render()) > 100
    plain = gym.make(ENV_ID, **SMALL)
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None  # no render_mode: warns, returns None


def test_draw_fcn_into_given_axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    pos = np.array([[1.0, 1.0], [2.9, 1.0], [5.0, 5.0]])
    out = draw_fcn(pos, np.ones(3), (8.0, 8.0), 2.0, np.array([[0, 1]]), np.array([True]),
                   node_labels=np.array([1, 1, 0]), predicted=np.array([1, 0, 0]), ax=ax)
    assert out is ax and len(ax.collections) == 2  # disks and FCN lines
    with pytest.raises(ValueError, match="node_labels"):
        draw_fcn(pos, np.ones(3), (8.0, 8.0), 0.0, np.zeros((0, 2)), np.zeros(0),
                 predicted=np.zeros(3), ax=ax)


def test_version_exported():
    assert isinstance(fcn_env.__version__, str)


# ---------------------------------------------------------------- issue 21 (env and jamming)
# N = 40 at phi = 0.83 with mu_s = mu_r = 10 shear-jams within 0.02 strain (about 200 steps,
# 0.3 s); its last sigma / rate before the simulator notices is about -1.6e14
JAMS = dict(n_particles=40, phi=0.83, stress=1000.0, mu_s=10.0, mu_r=10.0, seed=0,
            jam_strain=1e-3)


def test_jammed_run_reports_no_viscosity_in_advance_and_info():
    from fcn_env import SimConfig, Simulator

    sim = Simulator(SimConfig(**JAMS))
    for _ in range(5):
        r = sim.advance(strain=0.01)
        if r["jammed"]:
            break
    assert r["jammed"], "expected the dense frictional sample to jam"
    assert "eta_r" in r and math.isnan(r["eta_r"])
    env = gym.make(ENV_ID, strain_per_step=0.01, **JAMS)
    env.reset(options={"packing_seed": 0})
    for _ in range(5):
        _, _, term, _, info = env.step(np.array([1000.0], np.float32))
        if term:
            break
    assert term and info["jammed"] and math.isnan(info["eta_r"])


def test_jammed_run_prints_no_viscosity(capsys):
    import re

    from fcn_env.__main__ import main

    argv = ["--n", "40", "--phi", "0.83", "--stress", "1000", "--strain", "0.04",
            "--interval", "0.01", "--out", ""]
    for k in ("mu_s=10", "mu_r=10", "jam_strain=1e-3"):
        argv += ["--set", k]
    assert main(argv) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if re.match(r"\s+\d\.\d{3}\s", line)]
    assert rows and rows[-1][1] == "jammed", out
    assert "shear-jammed" in out and "eta_r = none (shear-jammed)" in out, out


def _checkpoint(tmp_path, name="ck.h5", **changes):
    env = gym.make(ENV_ID, **{**SMALL, **changes})
    env.reset(seed=3)
    env.step(np.array([env.unwrapped.config.stress], np.float32))
    path = tmp_path / name
    env.unwrapped.sim.save(path)
    return path


def test_reset_refuses_a_checkpoint_of_other_physics(tmp_path):
    ck = _checkpoint(tmp_path, phi=0.6, mu_s=1.0, stress=50.0)
    env = gym.make(ENV_ID, **SMALL)
    env.reset(seed=0)
    before = env.unwrapped.sim
    with pytest.raises(ValueError, match=r"another physics.*phi=0\.6 in the checkpoint vs 0\.65 "
                                         r"in the env; stress=50\.0 in the checkpoint vs 10\.0"
                                         r".*mu_s=1\.0 in the checkpoint vs 0\.5.*adopt_config"):
        env.reset(options={"checkpoint": ck})
    assert env.unwrapped.sim is before  # nothing was replaced
    # seed (the packing) and cost-only knobs may differ
    ok = _checkpoint(tmp_path, "ok.h5", seed=9, skin=0.3, solver="direct")
    _, info = env.reset(options={"checkpoint": ok})
    assert info["strain"] > 0


def test_reset_adopts_a_checkpoint_config_on_request(tmp_path):
    ck = _checkpoint(tmp_path, phi=0.6, mu_s=1.0, stress=50.0, n_particles=30)
    env = gym.make(ENV_ID, **SMALL)
    obs, info = env.reset(options={"checkpoint": ck, "adopt_config": True})
    cfg = env.unwrapped.config
    assert (cfg.phi, cfg.mu_s, cfg.stress, cfg.n_particles) == (0.6, 1.0, 50.0, 30)
    assert env.action_space.low[0] == pytest.approx(5.0)
    assert env.action_space.high[0] == pytest.approx(500.0)
    assert info["target_stress"] == 50.0 and obs in env.observation_space
    obs, *_ = env.step(np.array([400.0], np.float32))  # inside the adopted action space
    assert obs.nodes.shape == (30, 1)
    with pytest.raises(ValueError, match=r"adopt_config=1 is invalid"):
        env.reset(options={"checkpoint": ck, "adopt_config": 1})
    with pytest.raises(ValueError, match=r"adopt_config needs the option checkpoint"):
        env.reset(options={"adopt_config": True})


@pytest.mark.parametrize("options, match", [
    ({"stress": "abc"}, r"reset option stress='abc' is invalid: must be a finite number"),
    ({"stress": None}, r"reset option stress=None is invalid"),
    ({"checkpoint": None}, r"reset option checkpoint=None is invalid: must be a path"),
    ({"checkpoint": 3}, r"reset option checkpoint=3 is invalid: must be a path"),
])
def test_reset_option_errors_name_the_option(options, match):
    env = gym.make(ENV_ID, **SMALL)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("kwargs, match", [
    (dict(target_eta_r="x"), r"target_eta_r='x' is invalid: must be a finite number > 0"),
    (dict(max_strain="1"), r"max_strain='1' is invalid"),
    (dict(stress_low="a"), r"stress_low='a' is invalid"),
    (dict(edge_max_gap="a"), r"edge_max_gap='a' is invalid"),
])
def test_env_argument_errors_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ShearSuspensionEnv(**{**SMALL, **kwargs})


def test_numpy_scalars_are_accepted_as_numbers():
    env = ShearSuspensionEnv(**{**SMALL, "strain_per_step": np.float32(0.002),
                                "target_eta_r": np.float64(50.0), "max_strain": np.int64(1)})
    assert env.strain_per_step == 0.002 and env.target_eta_r == 50.0 and env.max_strain == 1.0
    env.reset(seed=0, options={"stress": np.float32(20.0)})
    assert env.sim.target_stress == 20.0


def test_reset_state_with_coincident_positions_names_the_particles():
    env = gym.make(ENV_ID, **SMALL)
    env.reset(seed=0)
    st = env.unwrapped.sim.state
    pos = st.positions.copy()
    pos[7] = pos[3]
    with pytest.raises(ConfigError, match=r"reset option state: positions: particles 3 and 7 "
                                          r"overlap by .* \(their centres coincide\)"):
        env.reset(options={"state": {"positions": pos, "radii": st.radii, "box": st.box}})
    pos = st.positions.copy()
    pos[5] = pos[2] + [0.3, 0.0]  # overlap ~1.7-2.1 a, beyond max_overlap_abort = 0.2 a
    with pytest.raises(ConfigError, match=r"particles 2 and 5 overlap by .*centres 0\.3 a apart"
                                          r".*max_overlap_abort=0\.2"):
        env.reset(options={"state": {"positions": pos, "radii": st.radii, "box": st.box}})


def test_step_after_the_episode_ended_raises(monkeypatch):
    env = gym.make(ENV_ID, max_strain=0.004, **SMALL)  # through gym.make's checker wrappers
    env.reset(seed=0)
    assert not env.step(np.array([10.0], np.float32))[3]
    assert env.step(np.array([10.0], np.float32))[3]
    with pytest.raises(gym.error.ResetNeeded, match=r"after the episode ended \(truncated: "
                                                    r"max_strain=0\.004 .*call reset\(\)"):
        env.step(np.array([10.0], np.float32))
    env.reset(seed=0)  # a reset starts a new episode
    env.step(np.array([10.0], np.float32))
    jam = gym.make(ENV_ID, strain_per_step=0.01, **JAMS)
    jam.reset(options={"packing_seed": 0})
    for _ in range(5):
        if jam.step(np.array([1000.0], np.float32))[2]:
            break
    with pytest.raises(gym.error.ResetNeeded, match=r"terminated: shear-jammed at strain"):
        jam.step(np.array([1000.0], np.float32))
