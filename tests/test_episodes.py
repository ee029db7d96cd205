"""Env-episode datasets (fcn_gnn.episodes, the sampler's ``episode`` mode) and the learning
inputs of fcn_env.graph (noise, overlap feature, to_pyg) that env, sampler and dataset share.

The central check: an episode of ``fcn_env/ShearSuspension-v0`` under a constant stress and the
sampler's direct ``steady`` path with the same seed give identical frames, graphs and labels
(exact equality, not a tolerance).

Consistency check (holds by construction): eta_r = target stress / shear rate in an episode's
rheology is its definition (``test_ramp_and_oscillation_episodes_follow_their_protocol``).
Validation against a closed form: ``test_dilute_ramp_episode_has_the_solvent_viscosity``; the
positional noise against its distribution (per-axis spread, mean, isotropy).
"""

import copy
import os
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch
from noise_stats import assert_isotropic_gaussian

import fcn_gnn.episodes as episodes_mod
from fcn_env import SimConfig, Simulator
from fcn_env.geometry import min_image_array
from fcn_env.graph import (
    build_graph,
    edge_labels,
    noisy_positions,
    pairs_reference,
)
from fcn_gnn.conditions import Condition
from fcn_gnn.dataset import FCNDataset, frame_to_data
from fcn_gnn.episodes import Protocol, make_env
from fcn_gnn.graphs import EXTRA_EDGE_FEATURES, build_features, edge_overlap
from fcn_gnn.io import IncompleteRunError, read_run
from fcn_gnn.sample import (
    SamplingSpec,
    ensure_dataset,
    frame_from_sim,
    run_path,
    sample_run,
    sampling_key,
)
from fcn_gnn.sample.cache import key_content

ROOT = Path(__file__).resolve().parent.parent
# dense enough for frictional contacts within 0.02 strain
CFG = SimConfig(n_particles=50, phi=0.76, stress=10.0, seed=3)
KW = dict(warmup_strain=0.02, frame_interval=0.02, rheology_interval=0.01)
GRAPH = dict(edge_features="paper+gap", node_features="radius+coordination",
             extra_edge_features=["overlap"])


def _frames_equal(fa, fb):
    for f in fields(fa):
        a, b = getattr(fa, f.name), getattr(fb, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == np.asarray(b).dtype, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b or (a != a and b != b), f.name


def _graphs_equal(ga, gb, keys=("x", "edge_index", "edge_attr", "y", "edge_y", "pos", "radius",
                                "overlap", "fcn_pairs", "fcn_states", "strain", "eta_r",
                                "z_mu", "box", "shift", "packing_seed")):
    for k in keys:
        a, b = getattr(ga, k), getattr(gb, k)
        assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), k


# ---------------------------------------------------------------------------- env path = direct
def test_env_episode_and_direct_path_give_identical_graphs_and_labels(tmp_path):
    (ep_path,) = ensure_dataset(CFG, "episode", 3, [CFG.seed], tmp_path, progress=False, **KW)
    ep = read_run(ep_path)
    meta = ep.attrs["meta"]
    assert meta["env_id"] == "fcn_env/ShearSuspension-v0" and meta["packing_seed"] == CFG.seed
    # today's direct path: the steady sampler, same config, same seed
    (st_path,) = ensure_dataset(CFG, "steady", 3, [CFG.seed], tmp_path, progress=False, **KW)
    assert st_path.parent != ep_path.parent
    st = read_run(st_path)
    assert ep.config == st.config
    assert len(ep.frames) == len(st.frames) == 3
    assert [f.strain for f in ep.frames] == pytest.approx([0.02, 0.04, 0.06], abs=1e-12)
    assert sum(int(np.sum(f.node_labels)) for f in ep.frames) > 0  # labels are not all 0
    for fa, fb in zip(ep.frames, st.frames, strict=True):
        _frames_equal(fa, fb)
    assert set(st.rheology) < set(ep.rheology)  # + target_stress
    for k in st.rheology:
        np.testing.assert_array_equal(ep.rheology[k], st.rheology[k], err_msg=k)
    # the trainer's graphs of both files
    ga = FCNDataset.from_runs([ep_path], **GRAPH)
    gb = FCNDataset.from_runs([st_path], **GRAPH)
    for a, b in zip(ga, gb, strict=True):
        _graphs_equal(a, b)
    # noisy inputs too (the noise is seeded by the run seed and the frame)
    noisy = dict(GRAPH, noise_sigma=[0.01, 0.001], noise_seed=7)
    ga, gb = FCNDataset.from_runs([ep_path], **noisy), FCNDataset.from_runs([st_path], **noisy)
    assert not torch.equal(ga[0].pos, torch.as_tensor(ep.frames[0].positions))
    for a, b in zip(ga, gb, strict=True):
        _graphs_equal(a, b)
    # and the env's own observations at those steps are the trainer's graph inputs
    env = make_env(CFG, KW["rheology_interval"])
    obs, info = env.reset(seed=CFG.seed, options={"packing_seed": CFG.seed})
    graphs = iter(FCNDataset.from_runs([st_path]))  # the env's default features: paper/radius
    for k in range(6):
        obs, _, terminated, truncated, info = env.step(np.array([CFG.stress]))
        assert not (terminated or truncated)
        if k % 2 == 1:
            g = next(graphs)
            np.testing.assert_array_equal(obs.nodes, g.x.numpy())
            np.testing.assert_array_equal(obs.edges, g.edge_attr.numpy())
            np.testing.assert_array_equal(obs.edge_links, g.edge_index.numpy().T)
            np.testing.assert_array_equal(info["node_labels"], g.y.numpy())
            np.testing.assert_array_equal(info["edge_labels"], g.edge_y.numpy())
    env.close()


# ---------------------------------------------------------------------------- protocols
def test_protocol_values():
    step = Protocol(kind="step", stress=10, stress_after=np.float64(50.0), step_strain=0.03)
    assert isinstance(step.stress_after, float) and step.stress_after == 50.0
    # the step applies from step 3 on although 3 * 0.01 = 0.030000000000000002 != 0.03
    np.testing.assert_array_equal(step.actions(5, 0.01), [10, 10, 10, 50, 50])
    ramp = Protocol(kind="ramp", stress=10, stress_end=30, ramp_start=0.01, ramp_end=0.03)
    np.testing.assert_allclose(ramp.actions(5, 0.01), [10, 10, 20, 30, 30], rtol=1e-12)
    osc = Protocol(kind="oscillation", stress=10, amplitude=np.float32(4), period=0.04)
    np.testing.assert_allclose(osc.actions(5, 0.01), [10, 14, 10, 6, 10], atol=1e-12)
    assert osc.phase == 0.0 and ramp.to_dict() == {
        "kind": "ramp", "stress": 10.0, "stress_end": 30.0, "ramp_start": 0.01, "ramp_end": 0.03}
    const = Protocol()
    assert const.to_dict() == {"kind": "constant", "stress": None}
    assert const.resolve(np.float64(7.0)).stress_at(5.0) == 7.0
    assert Protocol.from_value({"kind": "step", "stress_after": 5, "step_strain": 1}) == \
        Protocol(kind="step", stress_after=5.0, step_strain=1.0)
    assert Protocol.from_value("constant") == Protocol.from_value(None) == const


def test_step_protocol_changes_the_simulators_target_stress_at_the_step():
    cfg = SimConfig(n_particles=50, phi=0.70, stress=10.0, seed=1)
    step = Protocol(kind="step", stress_after=50.0, step_strain=0.03)
    run = sample_run(cfg, "episode", 6, warmup_strain=0.0, frame_interval=0.01,
                     rheology_interval=0.01, progress=False, protocol=step)
    meta = run.attrs["meta"]
    assert meta["protocol"] == {"kind": "step", "stress": 10.0, "stress_after": 50.0,
                                "step_strain": 0.03}
    np.testing.assert_array_equal(run.rheology["target_stress"], [10, 10, 10, 50, 50])
    # frame k is the state after step k-1; frame 0 the reset state at the initial target
    assert meta["frame_target_stress"] == [10.0, 10.0, 10.0, 10.0, 50.0, 50.0]
    # stress control: the measured sigma_xy is the target (consistency check, to round-off)
    sxy = [f.stress[0, 1] for f in run.frames[1:]]
    np.testing.assert_allclose(sxy, [10, 10, 10, 50, 50], rtol=1e-6)
    rate = run.rheology["shear_rate"]
    assert rate[3:].min() > 2.0 * rate[:3].max()  # 5x the stress: the sample shears faster
    # the same trajectory driven by hand: Simulator.target_stress set to 50 at strain 0.03
    sim = Simulator(cfg.replace(seed=meta["packing_seed"]))
    for k in range(5):
        sim.target_stress = 50.0 if k >= 3 else 10.0
        sim.advance(strain=0.01)
        _frames_equal(frame_from_sim(sim), run.frames[k + 1])


def test_ramp_and_oscillation_episodes_follow_their_protocol(tmp_path):
    cfg = SimConfig(n_particles=40, phi=0.70, stress=10.0)
    ramp = Protocol(kind="ramp", stress=5.0, stress_end=20.0, ramp_end=0.02)
    osc = {"kind": "oscillation", "amplitude": 5.0, "period": 0.04, "phase": np.pi / 2}
    (pr,) = ensure_dataset(cfg, "episode", 2, [0], tmp_path, progress=False, protocol=ramp,
                           warmup_strain=0.01, frame_interval=0.02, rheology_interval=0.01)
    (po,) = ensure_dataset(cfg, "episode", 2, [0], tmp_path, progress=False, protocol=osc,
                           warmup_strain=0.01, frame_interval=0.02, rheology_interval=0.01)
    assert pr.parent != po.parent  # the protocol is part of the cache key
    r, o = read_run(pr), read_run(po)
    np.testing.assert_allclose(r.rheology["target_stress"], [5.0, 12.5, 20.0], rtol=1e-12)
    np.testing.assert_allclose(o.rheology["target_stress"], [15.0, 10.0, 5.0], atol=1e-12)
    for run in (r, o):
        np.testing.assert_allclose([f.stress[0, 1] for f in run.frames],
                                   np.asarray(run.attrs["meta"]["frame_target_stress"]),
                                   rtol=1e-6)
        # consistency check: eta_r = target / rate is its definition
        np.testing.assert_allclose(run.rheology["eta_r"], run.rheology["target_stress"]
                                   / run.rheology["shear_rate"], rtol=1e-12)


def test_dilute_ramp_episode_has_the_solvent_viscosity():
    """Validation against a closed form: two disks 14.6 a apart in a 30.5 a box move with the
    flow, so under the ramp 5 -> 20 every interval shears at the stress the env applied in it
    (rate = sigma/sigma0) and eta_r = 1 (1e-12); a record of another stress than the one
    applied (e.g. the next interval's) gives eta_r != 1 here."""
    cfg = SimConfig(n_particles=2, phi=0.01, stress=10.0, seed=1)
    ramp = Protocol(kind="ramp", stress=5.0, stress_end=20.0, ramp_end=0.02)
    run = sample_run(cfg, "episode", 2, progress=False, protocol=ramp, warmup_strain=0.01,
                     frame_interval=0.02, rheology_interval=0.01)
    r = run.rheology
    assert all(len(f.contact_pairs) == 0 for f in run.frames)
    np.testing.assert_allclose(r["target_stress"], [5.0, 12.5, 20.0], rtol=1e-12)
    np.testing.assert_allclose(r["shear_rate"], r["target_stress"], rtol=1e-12)
    np.testing.assert_allclose(r["eta_r"], 1.0, rtol=1e-12)


# ---------------------------------------------------------------------------- cache, resume, data
def test_episode_keys_and_other_modes_keys():
    k = sampling_key(CFG, "episode", 3, **KW)
    assert k == sampling_key(CFG, "episode", 3, protocol={"kind": "constant"}, **KW)
    assert k != sampling_key(CFG, "steady", 3, **KW)
    assert k != sampling_key(CFG, "episode", 3, protocol={"kind": "constant", "stress": 20},
                             **KW)
    for mode, kw in (("steady", KW), ("transient", {"target_strain": 0.02})):
        # the existing modes hash exactly what they hashed before the episode mode existed
        rel = key_content(CFG, SamplingSpec(mode=mode, n_frames=3, **kw))["sampling"]
        assert "protocol" not in rel
    step = Protocol(kind="step", stress_after=20, step_strain=0.02)
    p = run_path("/c", CFG, "episode", 3, 0, protocol=step, **KW)
    assert p.name == "seed_0.h5" and p.parent.name == sampling_key(CFG, "episode", 3,
                                                                  protocol=step, **KW)


def test_interrupted_episode_resumes_identically(tmp_path, monkeypatch):
    step = {"kind": "step", "stress_after": 30.0, "step_strain": 0.03}
    kw = dict(warmup_strain=0.01, frame_interval=0.01, rheology_interval=0.01, protocol=step)
    ref = ensure_dataset(CFG, "episode", 4, [0], tmp_path / "ref", progress=False, **kw)[0]
    calls = {"n": 0}
    real = episodes_mod.frame_from_env

    def interrupting(env, info):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(env, info)

    monkeypatch.setattr(episodes_mod, "frame_from_env", interrupting)
    with pytest.raises(KeyboardInterrupt):
        ensure_dataset(CFG, "episode", 4, [0], tmp_path / "c", progress=False,
                       checkpoint_seconds=0, **kw)
    path = run_path(tmp_path / "c", CFG, "episode", 4, 0, **kw)
    partial = path.with_name(path.name + ".partial")
    assert not path.exists() and partial.exists()
    with pytest.raises(IncompleteRunError):
        read_run(partial)
    assert len(read_run(partial, allow_incomplete=True).frames) == 2
    calls["n"] = -100
    (p,) = ensure_dataset(CFG, "episode", 4, [0], tmp_path / "c", progress=False,
                          checkpoint_seconds=0, **kw)
    assert p == path and calls["n"] == -100 + 2  # only the missing frames were made
    assert not partial.exists() and not path.with_name(path.name + ".simckpt").exists()
    a, b = read_run(ref), read_run(p)
    for fa, fb in zip(a.frames, b.frames, strict=True):
        _frames_equal(fa, fb)
    for k in a.rheology:
        np.testing.assert_array_equal(a.rheology[k], b.rheology[k], err_msg=k)
    assert a.attrs["meta"]["frame_target_stress"] == b.attrs["meta"]["frame_target_stress"] \
        == [10.0, 10.0, 10.0, 30.0]  # frames at strain 0.01 ... 0.04; the step from 0.03 on


def test_a_protocol_condition_is_a_dataset_like_any_other(tmp_path):
    spec = Condition.from_mapping({
        "name": "step", "sim": {"n_particles": 40, "phi": 0.72, "stress": 10.0},
        "mode": "episode", "n_frames": 2, "seeds": [0, 1],
        "mode_kwargs": {"protocol": {"kind": "step", "stress_after": 40.0, "step_strain": 0.02},
                        "warmup_strain": 0.01, "frame_interval": 0.02,
                        "rheology_interval": 0.01}})
    ds = FCNDataset.from_spec(spec, tmp_path, progress=False)
    assert len(ds) == 4 and len(ds.paths) == 2
    assert [float(g.strain) for g in ds] == pytest.approx([0.01, 0.03] * 2, abs=1e-12)
    assert all(p.parent.name == sampling_key(spec.sim_config(), "episode", 2,
                                             **spec.mode_kwargs) for p in ds.paths)
    assert len({int(g.packing_seed) for g in ds}) == 2  # one packing per run seed


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw, match", [
    (dict(kind="bogus"), r"protocol.kind='bogus' is invalid; allowed: \['constant', 'step'"),
    (dict(kind="step", stress_after=50.0), r"kind 'step' needs \['step_strain'\]"),
    (dict(kind="step", stress_after=50, step_strain=0.1, amplitude=1.0),
     r"protocol.amplitude=1.0 is not a parameter of kind 'step'; its parameters: \['stress', "),
    (dict(kind="step", stress_after=-5, step_strain=0.1),
     r"protocol.stress_after=-5.0 is invalid: must be > 0"),
    (dict(kind="ramp", stress_end=5, ramp_start=0.2, ramp_end=0.1),
     r"protocol.ramp_end=0.1 is invalid: must be > protocol.ramp_start=0.2"),
    (dict(kind="oscillation", stress=10, amplitude=12, period=0.1),
     r"protocol.amplitude=12.0 is invalid: must lie in \[0, stress=10.0\)"),
    (dict(kind="oscillation", amplitude=1, period=0.0),
     r"protocol.period=0.0 is invalid: must be > 0"),
    (dict(kind="constant", stress="ten"), r"protocol.stress='ten' is invalid: must be a number"),
    (dict(kind="constant", stress=float("nan")), r"protocol.stress=nan is invalid: must be finite"),
    (dict(kind="step", stress_after=5, step_strain=True), r"step_strain=True is invalid"),
])
def test_bad_protocol_names_the_parameter(kw, match):
    with pytest.raises(ValueError, match=match):
        Protocol(**kw)


def test_bad_episode_arguments(tmp_path):
    with pytest.raises(ValueError, match=r"protocol: unknown key\(s\) \['strain'\]"):
        Protocol.from_value({"kind": "step", "strain": 0.1})
    with pytest.raises(ValueError, match=r"protocol.stress_after=500.0 is outside the env's "
                                         r"action range \[stress_low=1.0, stress_high=100.0\]"):
        ensure_dataset(CFG, "episode", 2, [0], tmp_path / "c", progress=False,
                       protocol={"kind": "step", "stress_after": 500, "step_strain": 0.1}, **KW)
    assert not (tmp_path / "c").exists()  # refused before anything was written
    with pytest.raises(ValueError, match=r"protocol.amplitude=9.5 is outside the env's action "
                                         r"range .* \(the target stress reaches 0.5\)"):
        sample_run(CFG, "episode", 2, progress=False,
                   protocol={"kind": "oscillation", "amplitude": 9.5, "period": 0.1}, **KW)
    with pytest.raises(ValueError, match=r"only used by mode='episode' \(mode='steady'\)"):
        sample_run(CFG, "steady", 2, progress=False, protocol={"kind": "constant"}, **KW)
    with pytest.raises(ValueError, match="frame_interval=0.015 must be a whole multiple"):
        sample_run(CFG, "episode", 2, frame_interval=0.015, rheology_interval=0.01)


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "fcn_gnn.sample", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_cli_episode_and_bad_protocol(tmp_path):
    tiny = ["sim=tiny", "sim.n_particles=16", "mode=episode", "n_frames=2", "warmup_strain=0.01",
            "frame_interval=0.01", "progress=false", f"cache_dir={tmp_path / 'cache'}",
            "protocol.kind=step", "protocol.step_strain=0.01"]
    r = _cli(*tiny, "protocol.stress_after=20", f"hydra.run.dir={tmp_path / 'r1'}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (line,) = [x for x in r.stdout.splitlines() if x.endswith(".h5")]
    run = read_run(line)
    assert run.attrs["meta"]["frame_target_stress"] == [10.0, 20.0]
    assert run.attrs["meta"]["sampling"]["protocol"]["stress_after"] == 20.0
    r = _cli(*tiny, "protocol.stress_after=0", f"hydra.run.dir={tmp_path / 'r2'}", cwd=tmp_path)
    assert r.returncode != 0 and "protocol.stress_after=0.0 is invalid: must be > 0" in r.stderr
    r = _cli(*tiny[:2], "protocol.kind=ramp", f"cache_dir={tmp_path / 'cache'}",
             f"hydra.run.dir={tmp_path / 'r3'}", cwd=tmp_path)
    assert r.returncode != 0 and "only used with mode=episode" in r.stderr


# ---------------------------------------------------------------------------- fcn_env.graph inputs
def test_graph_learning_inputs():
    rng = np.random.default_rng(0)
    sim = Simulator(SimConfig(n_particles=40, phi=0.78, stress=10.0, seed=2))
    sim.advance(strain=0.02)
    st = sim.state
    g, overlap = build_features(st.positions, st.radii, st.box, st.shift, **{
        k: v for k, v in GRAPH.items()}, overlap_scale=1e-3)
    assert EXTRA_EDGE_FEATURES == ("overlap",) and g.edges.shape[1] == 7
    # the overlap against the brute-force image search, and the overlap column against it
    pairs, _, _, r = pairs_reference(st.positions, st.radii, st.box, st.shift, 0.5)
    m = len(pairs)
    np.testing.assert_array_equal(g.edge_links[:m], pairs)
    np.testing.assert_allclose(overlap[:m], st.radii[pairs[:, 0]] + st.radii[pairs[:, 1]] - r,
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(overlap[:m], overlap[m:])
    assert np.any(overlap > 0)
    np.testing.assert_array_equal(g.edges[:, 6], (np.maximum(overlap, 0) / 1e-3)
                                  .astype(np.float32))
    np.testing.assert_array_equal(g.edges[:, 5], -overlap.astype(np.float32))  # the gap column
    base = build_graph(st.positions, st.radii, st.box, st.shift, 0.5, "radius+coordination",
                       "paper+gap")
    np.testing.assert_array_equal(g.edges[:, :6], base.edges)
    np.testing.assert_array_equal(edge_overlap(st.positions, st.radii, g.edge_links, st.box,
                                               st.shift), overlap)
    # noise: reproducible, of the asked size, wrapped into the box; 0 draws nothing
    a = noisy_positions(st.positions, st.box, st.shift, 0.05, np.random.default_rng(5))
    b = noisy_positions(st.positions, st.box, st.shift, 0.05, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    lx, ly = st.box
    assert np.all(a >= 0) and np.all(a[:, 0] < lx) and np.all(a[:, 1] < ly)
    # its distribution: the displacements (Lees-Edwards minimum image, so that crossings of
    # either boundary count) of 50 draws, n = 2000 per axis: per-axis std 0.05 within 5
    # standard errors (8 %), means and x-y correlation within 5 standard errors of 0
    draws = np.random.default_rng(6)
    d = np.concatenate([min_image_array(noisy_positions(st.positions, st.box, st.shift, 0.05,
                                                        draws) - st.positions, st.box, st.shift)
                        for _ in range(50)])
    assert_isotropic_gaussian(d, 0.05)
    state = rng.bit_generator.state
    np.testing.assert_array_equal(noisy_positions(st.positions, st.box, st.shift, 0.0, rng),
                                  st.positions)
    assert rng.bit_generator.state == state
    # the dataset's graph is these inputs (frame_to_data adds labels and the condition)
    fr = frame_from_sim(sim)
    data = frame_to_data(fr, sim.config, **GRAPH)
    np.testing.assert_array_equal(data.edge_attr.numpy(), g.edges)
    np.testing.assert_array_equal(data.overlap.numpy(), overlap)
    with pytest.raises(ValueError, match=r"extra_edge_features entry 'gap2' is not supported; "
                                         r"allowed: \['overlap'\]"):
        build_features(st.positions, st.radii, st.box, st.shift, extra_edge_features=["gap2"])
    with pytest.raises(ValueError, match=r"overlap_scale=0.0 is invalid"):
        build_features(st.positions, st.radii, st.box, st.shift,
                       extra_edge_features=["overlap"], overlap_scale=0.0)
    with pytest.raises(ValueError, match=r"noise sigma=-0.1 is invalid"):
        noisy_positions(st.positions, st.box, st.shift, -0.1, rng)


def test_env_observation_noise_is_the_graph_modules():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    kw = dict(n_particles=50, phi=0.76, strain_per_step=0.01)
    clean = gym.make("fcn_env/ShearSuspension-v0", **kw)
    noisy = gym.make("fcn_env/ShearSuspension-v0", obs_noise=np.float64(0.02), **kw)
    clean.reset(seed=4)
    first, _ = noisy.reset(seed=4)
    max_gap = noisy.unwrapped.edge_max_gap
    for _ in range(3):
        rng = copy.deepcopy(noisy.unwrapped.np_random)
        oc, _, _, _, ic = clean.step(np.array([10.0]))
        on, _, _, _, inn = noisy.step(np.array([10.0]))
        st = noisy.unwrapped.sim.state
        # the noise is on the inputs only: same trajectory, same (clean) node labels
        np.testing.assert_array_equal(st.positions, clean.unwrapped.sim.state.positions)
        np.testing.assert_array_equal(inn["node_labels"], ic["node_labels"])
        g = build_graph(noisy_positions(st.positions, st.box, st.shift, 0.02, rng), st.radii,
                        st.box, st.shift, max_gap)
        for a, b in zip(on, g, strict=True):
            np.testing.assert_array_equal(a, b)
        assert on.edges.shape != oc.edges.shape or not np.array_equal(on.edges, oc.edges)
        np.testing.assert_array_equal(inn["edge_labels"], edge_labels(
            on.edge_links, ic["contact_pairs"], ic["contact_states"], missing="ignore"))
    assert ic["Z_mu"] > 0
    again, _ = noisy.reset(seed=4)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    check_env(gym.make("fcn_env/ShearSuspension-v0", n_particles=24, phi=0.65,
                       strain_per_step=0.002, obs_noise=0.01).unwrapped)
    for bad in (-0.1, float("inf"), "0.1", True):
        with pytest.raises(ValueError, match=r"obs_noise=.* is invalid: must be a finite number "
                                             r">= 0 \(standard deviation"):
            gym.make("fcn_env/ShearSuspension-v0", n_particles=24, obs_noise=bad)


def test_env_packing_seed_option():
    import gymnasium as gym

    kw = dict(n_particles=24, phi=0.65, strain_per_step=0.002)
    env = gym.make("fcn_env/ShearSuspension-v0", **kw)
    env.reset(seed=9, options={"packing_seed": np.int64(5)})
    direct = Simulator(SimConfig(n_particles=24, phi=0.65, seed=5))
    np.testing.assert_array_equal(env.unwrapped.sim.state.positions, direct.state.positions)
    assert env.unwrapped.packing_seed == 5
    after_option = env.unwrapped.np_random.integers(0, 2**31 - 1)
    env.reset(seed=9)  # the option does not shift the np_random stream
    assert env.unwrapped.packing_seed != 5
    assert env.unwrapped.np_random.integers(0, 2**31 - 1) == after_option
    for bad in (-1, 1.5, True, "5"):
        with pytest.raises(ValueError, match=r"reset option packing_seed=.* is invalid: must be "
                                             r"an integer >= 0"):
            env.reset(seed=0, options={"packing_seed": bad})
    with pytest.raises(ValueError, match=r"at most one of 'checkpoint', 'state' and "
                                         r"'packing_seed'"):
        env.reset(options={"packing_seed": 1, "state": direct.state})
