"""fcn_gnn.io and fcn_gnn.sample: run files, sampling modes, cache, resumption, CLI.

Consistency check (holds by construction): eta_r = stress / shear rate in a run's rheology is
its definition (``test_sample_steady``).  Validation of the recorded rheology against a closed
form: ``test_dilute_run_records_the_solvent_viscosity``.
"""

import json
import os
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import h5py
import numpy as np
import pytest

import fcn_env
import fcn_gnn.sample.cache as cache_mod
import fcn_gnn.sample.record as record_mod
from fcn_env import SimConfig, Simulator
from fcn_gnn import CONF_DIR
from fcn_gnn.io import (
    DatasetError,
    IncompleteRunError,
    read_run,
    write_run,
)
from fcn_gnn.sample import ensure_dataset, frame_from_sim, sample_run, sampling_key, start_seed

ROOT = Path(__file__).resolve().parent.parent
CFG = SimConfig(n_particles=16, phi=0.6, stress=10.0)
STEADY = dict(warmup_strain=0.02, frame_interval=0.01, rheology_interval=0.01)
TRANSIENT = dict(target_strain=0.015, rheology_interval=0.01)
STRAINS = dict(strains=[0.01, 0.03], frames_after=1, steady_from=0.03, frame_interval=0.01,
               rheology_interval=0.01)


def _frames_equal(fa, fb):
    for f in fields(fa):
        a, b = getattr(fa, f.name), getattr(fb, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b or (a != a and b != b), f.name


def _some_frames(n=3):
    sim = Simulator(SimConfig(n_particles=30, phi=0.75, stress=10.0, seed=3))
    frames = []
    for _ in range(n):
        sim.advance(strain=0.02)
        frames.append(frame_from_sim(sim))
    return sim, frames


# ---------------------------------------------------------------------------- io
def test_write_read_round_trip(tmp_path):
    sim, frames = _some_frames()
    assert sum(len(f.contact_pairs) for f in frames) > 0
    rheo = {"strain": np.linspace(0, 1, 7), "eta_r": np.arange(7.0)}
    meta = {"mode": "steady", "note": None, "nested": {"a": [1, 2]}}
    p = write_run(tmp_path / "run.h5", sim.config, frames, rheo, meta)
    assert sorted(os.listdir(tmp_path)) == ["run.h5"]  # no temporary file left
    run = read_run(p)
    assert run.config == sim.config
    assert run.attrs["complete"] is True or run.attrs["complete"] == 1
    assert run.attrs["fcn_env_version"] == fcn_env.__version__
    assert run.attrs["meta"] == meta
    assert len(run.frames) == 3
    for a, b in zip(frames, run.frames, strict=True):
        _frames_equal(a, b)
    assert run.frames[0].positions.dtype == np.float64
    assert run.frames[0].contact_pairs.dtype == np.int64
    assert run.frames[0].node_labels.dtype == np.int8
    for k, v in rheo.items():
        np.testing.assert_array_equal(run.rheology[k], v)
    with h5py.File(p) as f:  # config as attributes, None stored as "None"
        assert f["config"].attrs["kn"] == "None"
        assert f["config"].attrs["phi"] == 0.75
    assert read_run(p, frames=False).frames == []


def test_write_is_atomic_on_failure(tmp_path):
    sim, frames = _some_frames(1)
    frames[0].normal_forces = frames[0].normal_forces[:-1] if len(frames[0].normal_forces) \
        else np.zeros(3)
    with pytest.raises(ValueError, match="normal_forces"):
        write_run(tmp_path / "bad.h5", sim.config, frames)
    assert os.listdir(tmp_path) == []


def test_reader_refuses_incomplete_version_mismatch_and_corrupt(tmp_path):
    sim, frames = _some_frames(2)
    p = write_run(tmp_path / "inc.h5", sim.config, frames, complete=False)
    with pytest.raises(IncompleteRunError, match=r"inc\.h5.*incomplete"):
        read_run(p)
    assert len(read_run(p, allow_incomplete=True).frames) == 2

    p = write_run(tmp_path / "ver.h5", sim.config, frames)
    with h5py.File(p, "r+") as f:
        f.attrs["fcn_env_version"] = "0.0.0-old"
    with pytest.raises(DatasetError, match=r"ver\.h5.*0\.0\.0-old.*regenerate"):
        read_run(p)
    assert len(read_run(p, check_version=False).frames) == 2

    p = write_run(tmp_path / "trunc.h5", sim.config, frames)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"trunc\.h5.*corrupt"):
        read_run(p)

    (tmp_path / "garbage.h5").write_bytes(b"not hdf5 at all" * 100)
    with pytest.raises(DatasetError, match=r"garbage\.h5.*corrupt"):
        read_run(tmp_path / "garbage.h5")
    with pytest.raises(DatasetError, match="no such run file"):
        read_run(tmp_path / "missing.h5")


def test_checksum_detects_flipped_bytes(tmp_path):
    sim, frames = _some_frames(2)
    p = write_run(tmp_path / "flip.h5", sim.config, frames)
    with h5py.File(p) as f:
        off = f["frames/positions"].id.get_offset() if f["frames/positions"].chunks is None \
            else f["frames/positions"].id.get_chunk_info(0).byte_offset
    raw = bytearray(p.read_bytes())
    for k in range(off + 20, off + 40):
        raw[k] ^= 0xFF
    p.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match=r"flip\.h5"):
        read_run(p)


# ---------------------------------------------------------------------------- sampling
def test_sample_steady():
    run = sample_run(CFG, "steady", 3, progress=False, **STEADY)
    assert len(run.frames) == 3
    np.testing.assert_allclose([f.strain for f in run.frames], [0.02, 0.03, 0.04], atol=1e-9)
    r = run.rheology
    assert set(r) >= {"strain", "shear_rate", "eta_r", "Z", "Z_mu", "time", "substeps"}
    assert len(r["strain"]) == 4 and np.all(np.diff(r["strain"]) > 0)
    # consistency check: eta_r = sigma / rate is its definition
    np.testing.assert_allclose(r["eta_r"], CFG.stress / r["shear_rate"])
    assert {f.packing_seed for f in run.frames} == {CFG.seed}
    assert run.attrs["meta"]["sampling"]["mode"] == "steady"
    # the frames are the simulator's own states
    sim = Simulator(CFG)
    sim.advance(strain=0.01)
    sim.advance(strain=0.01)
    _frames_equal(frame_from_sim(sim), run.frames[0])


def test_dilute_run_records_the_solvent_viscosity():
    """Validation against a closed form: two disks 14.6 a apart in a 30.5 a box (no
    lubrication pair, no contact) move with the flow, so every rheology record has
    rate = sigma/sigma0 = 10, eta_r = 1 and a time step of strain / 10 (1e-12)."""
    cfg = SimConfig(n_particles=2, phi=0.01, stress=10.0, seed=1)
    run = sample_run(cfg, "steady", 3, progress=False, **STEADY)
    assert all(len(f.contact_pairs) == 0 for f in run.frames)
    r = run.rheology
    np.testing.assert_allclose(r["shear_rate"], 10.0, rtol=1e-12)
    np.testing.assert_allclose(r["eta_r"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.diff(r["time"]), np.diff(r["strain"]) / 10.0, rtol=1e-9)


def test_sample_transient_independent_starts():
    run = sample_run(CFG, "transient", 3, progress=False, **TRANSIENT)
    assert len(run.frames) == 3
    np.testing.assert_allclose([f.strain for f in run.frames], 0.015, atol=1e-9)
    seeds = [f.packing_seed for f in run.frames]
    assert seeds == [start_seed(CFG.seed, k) for k in range(3)] and len(set(seeds)) == 3
    assert not np.array_equal(run.frames[0].positions, run.frames[1].positions)
    np.testing.assert_array_equal(np.unique(run.rheology["start"]), [0, 1, 2])


def test_sample_strains_records_the_listed_strains_of_each_start():
    run = sample_run(CFG, "strains", 2, progress=False, **STRAINS)
    # per start: a frame at 0.01, one at 0.03 (>= steady_from) and frames_after=1 more
    np.testing.assert_allclose([f.strain for f in run.frames], [0.01, 0.03, 0.04] * 2,
                               atol=1e-9)
    meta = run.attrs["meta"]
    assert meta["frame_strains"] == [0.01, 0.03, 0.03] * 2
    assert meta["frame_starts"] == [0, 0, 0, 1, 1, 1] and meta["jammed_starts"] == []
    assert [f.packing_seed for f in run.frames] == [start_seed(CFG.seed, k)
                                                    for k in (0, 0, 0, 1, 1, 1)]
    np.testing.assert_array_equal(np.unique(run.rheology["start"]), [0, 1])
    # a start sheared from rest through the listed strains is the transient start to each one
    for target, i in ((0.01, 0), (0.03, 1), (0.03, 4)):
        tr = sample_run(CFG, "transient", 2, progress=False, target_strain=target,
                        rheology_interval=0.01)
        _frames_equal(tr.frames[i // 3], run.frames[i])
    assert meta["sampling"] == {"mode": "strains", "n_frames": 2, "strains": [0.01, 0.03],
                                "frames_after": 1, "steady_from": 0.03, "frame_interval": 0.01,
                                "rheology_interval": 0.01}


def test_strains_mode_leaves_the_other_modes_keys_alone(tmp_path):
    from fcn_gnn.sample import SamplingSpec

    for mode, kw in (("steady", STEADY), ("transient", TRANSIENT)):
        rel = SamplingSpec(mode=mode, n_frames=2, **kw).relevant()
        assert not {"strains", "frames_after", "steady_from"} & set(rel)
    k1 = sampling_key(CFG, "strains", 2, **STRAINS)
    assert k1 != sampling_key(CFG, "strains", 2, **{**STRAINS, "frames_after": 2})
    assert k1 != sampling_key(CFG, "strains", 2, **{**STRAINS, "strains": [0.01, 0.02]})
    with pytest.raises(ValueError, match=r"strains=\[0.03, 0.01\] is invalid: a non-empty, "
                                         r"increasing list"):
        sample_run(CFG, "strains", 1, strains=[0.03, 0.01])
    with pytest.raises(ValueError, match="strains entry 0.015 must be a whole multiple"):
        sample_run(CFG, "strains", 1, strains=[0.015])
    with pytest.raises(ValueError, match="frames_after=-1 is invalid"):
        sample_run(CFG, "strains", 1, strains=[0.01], frames_after=-1)


def test_strains_run_resumes_identically(tmp_path, monkeypatch):
    ref = ensure_dataset(CFG, "strains", 3, [0], tmp_path / "ref", progress=False, **STRAINS)[0]
    calls = {"n": 0}
    real = record_mod.frame_from_sim

    def interrupting(sim):
        calls["n"] += 1
        if calls["n"] == 5:  # in the second start (3 frames per start)
            raise KeyboardInterrupt
        return real(sim)

    monkeypatch.setattr(record_mod, "frame_from_sim", interrupting)
    with pytest.raises(KeyboardInterrupt):
        ensure_dataset(CFG, "strains", 3, [0], tmp_path / "c", progress=False,
                       checkpoint_seconds=0, **STRAINS)
    key_dir = tmp_path / "c" / sampling_key(CFG, "strains", 3, **STRAINS)
    assert len(read_run(key_dir / "seed_0.h5.partial", allow_incomplete=True).frames) == 3
    calls["n"] = -100
    (p,) = ensure_dataset(CFG, "strains", 3, [0], tmp_path / "c", progress=False,
                          checkpoint_seconds=0, **STRAINS)
    assert calls["n"] == -100 + 6  # only starts 1 and 2 were sampled again
    a, b = read_run(ref), read_run(p)
    assert len(b.frames) == 9 and b.attrs["meta"]["frame_starts"] == a.attrs["meta"][
        "frame_starts"]
    for fa, fb in zip(a.frames, b.frames, strict=True):
        _frames_equal(fa, fb)
    for k in a.rheology:
        np.testing.assert_array_equal(a.rheology[k], b.rheology[k])


def test_sampling_arguments_are_validated():
    with pytest.raises(ValueError, match="mode='bogus'.*allowed"):
        sample_run(CFG, "bogus", 2)
    with pytest.raises(ValueError, match="frame_interval=0.015 must be a whole multiple"):
        sample_run(CFG, "steady", 2, frame_interval=0.015, rheology_interval=0.01)
    with pytest.raises(ValueError, match="n_frames"):
        sample_run(CFG, "steady", 0)
    with pytest.raises(TypeError, match="unknown sampling argument"):
        ensure_dataset(CFG, "steady", 2, [0], "/nonexistent", warmup=1.0)


# ---------------------------------------------------------------------------- cache
def test_ensure_dataset_writes_and_reuses(tmp_path, monkeypatch):
    paths = ensure_dataset(CFG, "steady", 2, [0, 1], tmp_path, progress=False, **STEADY)
    key = sampling_key(CFG, "steady", 2, **STEADY)
    assert paths == [tmp_path / key / "seed_0.h5", tmp_path / key / "seed_1.h5"]
    assert (tmp_path / key / "sampling.json").exists()
    r0, r1 = read_run(paths[0]), read_run(paths[1])
    assert r0.config.seed == 0 and r1.config.seed == 1
    assert not np.array_equal(r0.frames[0].positions, r1.frames[0].positions)
    assert not list((tmp_path / key).glob("*.partial"))

    def boom(*a, **k):
        raise AssertionError("must not resample a cached run")

    monkeypatch.setattr(cache_mod, "run_spec", boom)
    assert ensure_dataset(CFG, "steady", 2, [0, 1], tmp_path, progress=False, **STEADY) == paths
    # another condition, mode or spec is another key
    assert sampling_key(CFG.replace(phi=0.61), "steady", 2, **STEADY) != key
    assert sampling_key(CFG, "steady", 3, **STEADY) != key
    assert sampling_key(CFG.replace(seed=5), "steady", 2, **STEADY) == key  # seed not hashed
    assert sampling_key(CFG, "transient", 2, **TRANSIENT) != key


def test_ensure_dataset_corrupt_file_is_a_clear_error(tmp_path):
    (p,) = ensure_dataset(CFG, "steady", 2, [0], tmp_path, progress=False, **STEADY)
    data = p.read_bytes()
    p.write_bytes(data[:-200])
    with pytest.raises(DatasetError, match=rf"cached run is unusable: {p}.*on_corrupt"):
        ensure_dataset(CFG, "steady", 2, [0], tmp_path, progress=False, **STEADY)
    (p2,) = ensure_dataset(CFG, "steady", 2, [0], tmp_path, progress=False,
                           on_corrupt="regenerate", **STEADY)
    assert p2 == p and len(read_run(p).frames) == 2
    assert p.with_name(p.name + ".corrupt").exists()


def test_incomplete_file_is_regenerated(tmp_path):
    (p,) = ensure_dataset(CFG, "steady", 2, [0], tmp_path, progress=False, **STEADY)
    good = read_run(p)
    write_run(p, good.config, good.frames[:1], meta=good.attrs["meta"], complete=False)
    (p2,) = ensure_dataset(CFG, "steady", 2, [0], tmp_path, progress=False, **STEADY)
    again = read_run(p2)
    assert len(again.frames) == 2
    _frames_equal(again.frames[1], good.frames[1])


@pytest.mark.parametrize("mode, kw, n", [("steady", STEADY, 4), ("transient", TRANSIENT, 4)])
def test_interrupted_run_resumes_identically(tmp_path, monkeypatch, mode, kw, n):
    ref = ensure_dataset(CFG, mode, n, [0], tmp_path / "ref", progress=False, **kw)[0]
    calls = {"n": 0}
    real = record_mod.frame_from_sim

    def interrupting(sim):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(sim)

    monkeypatch.setattr(record_mod, "frame_from_sim", interrupting)
    with pytest.raises(KeyboardInterrupt):
        ensure_dataset(CFG, mode, n, [0], tmp_path / "c", progress=False,
                       checkpoint_seconds=0, **kw)
    key_dir = tmp_path / "c" / sampling_key(CFG, mode, n, **kw)
    assert not (key_dir / "seed_0.h5").exists()
    partial = key_dir / "seed_0.h5.partial"
    assert partial.exists()
    with pytest.raises(IncompleteRunError):
        read_run(partial)
    assert len(read_run(partial, allow_incomplete=True).frames) == 2

    calls["n"] = -100  # no more interruptions; count the frames the resumed run makes
    (p,) = ensure_dataset(CFG, mode, n, [0], tmp_path / "c", progress=False,
                          checkpoint_seconds=0, **kw)
    assert calls["n"] == -100 + (n - 2)  # only the missing frames were sampled
    assert not partial.exists() and not (key_dir / "seed_0.h5.simckpt").exists()
    a, b = read_run(ref), read_run(p)
    assert len(b.frames) == n
    for fa, fb in zip(a.frames, b.frames, strict=True):
        _frames_equal(fa, fb)
    for k in a.rheology:
        np.testing.assert_array_equal(a.rheology[k], b.rheology[k])


# ---------------------------------------------------------------------------- config + CLI
def test_sim_presets_match_simconfig():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    names = sorted(p.stem for p in (CONF_DIR / "sim").glob("*.yaml"))
    assert {"default", "phi_sigma", "sliding_friction", "rolling_friction", "strain"} <= set(names)
    defaults = {f.name: f.default for f in fields(SimConfig)}
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for name in names:
            cfg = compose(config_name="sample", overrides=[f"sim={name}"])
            sim = OmegaConf.to_container(cfg.sim)
            assert set(sim) == set(defaults) - {"seed"}, name
            SimConfig.from_dict(sim)  # valid
            if name == "default":
                assert sim == {k: v for k, v in defaults.items() if k != "seed"}, \
                    "fcn_gnn/conf/sim/default.yaml must list every SimConfig field with its default"
        strain = compose(config_name="sample", overrides=["sim=strain"]).sim
        assert strain.critical_load == 0.0 and strain.phi == 0.76 and strain.mu_s == 0.5


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "fcn_gnn.sample", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


TINY = ["sim=tiny", "sim.n_particles=16", "n_frames=2", "warmup_strain=0.01",
        "frame_interval=0.01", "progress=false"]


def test_cli_run_and_joblib_sweep(tmp_path):
    cache = tmp_path / "cache"
    r = _cli(*TINY, "seeds=[0,1]", f"cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x.endswith(".h5")]
    assert [Path(x).name for x in lines] == ["seed_0.h5", "seed_1.h5"]
    assert [len(read_run(x).frames) for x in lines] == [2, 2]
    r = _cli("-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *TINY, "sim.phi=0.5,0.55",
             "seeds=0", f"cache_dir={cache}", f"hydra.sweep.dir={tmp_path / 'sweep'}",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    keys = sorted(d.name for d in cache.iterdir())
    assert len(keys) == 3  # the single run (phi 0.6) and the two sweep points
    phis = sorted(read_run(next((cache / k).glob("seed_0.h5"))).config.phi for k in keys)
    assert phis == [0.5, 0.55, 0.6]


def test_cli_sweep_with_corrupt_file_fails_loudly(tmp_path):
    cache = tmp_path / "cache"
    cfg = SimConfig(n_particles=16, phi=0.55, stress=10.0)
    (p,) = ensure_dataset(cfg, "steady", 2, [0], cache, progress=False, warmup_strain=0.01,
                          frame_interval=0.01)
    p.write_bytes(b"garbage")
    r = _cli("-m", "hydra/launcher=joblib", *TINY, "sim.phi=0.5,0.55", f"cache_dir={cache}",
             f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    assert r.returncode != 0
    assert "cached run is unusable" in r.stderr and str(p) in r.stderr


def test_cli_bad_value_names_field(tmp_path):
    r = _cli(*TINY, "sim.phi=1.5", f"cache_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'r'}",
             cwd=tmp_path)
    assert r.returncode != 0 and "SimConfig.phi=1.5 is invalid" in r.stderr


def test_concurrent_samplers_of_one_run_share_it(tmp_path):
    """Two processes asking for the same run: one samples it, the other waits and reuses."""
    cache = tmp_path / "cache"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    procs = [subprocess.Popen([sys.executable, "-m", "fcn_gnn.sample", *TINY, "n_frames=4",
                               f"cache_dir={cache}", f"hydra.run.dir={tmp_path / f'r{k}'}"],
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for k in range(2)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert sum("wrote " in o for o in outs) == 1 and sum("reusing " in o for o in outs) == 1
    (path,) = {x for o in outs for x in o.splitlines() if x.startswith(str(cache))}
    assert len(read_run(path).frames) == 4


def test_jammed_run_is_stored_complete_and_flagged(tmp_path, monkeypatch):
    real = Simulator.advance
    calls = {"n": 0}

    def jamming(self, **kw):
        out = real(self, **kw)
        calls["n"] += 1
        if calls["n"] == 4:  # warm-up (2) + 1 frame interval, then the sample jams
            self.jammed = True
            out = {**out, "jammed": True}
        return out

    monkeypatch.setattr(Simulator, "advance", jamming)
    (p,) = ensure_dataset(CFG, "steady", 5, [0], tmp_path, progress=False, **STEADY)
    run = read_run(p)
    assert len(run.frames) == 2  # frames at strain 0.02 and 0.03; jammed during the next
    assert run.attrs["meta"]["jammed"] is True
    assert run.attrs["meta"]["jammed_at_strain"] == pytest.approx(0.04)
    calls["n"] = 0
    run = sample_run(CFG, "transient", 2, progress=False, target_strain=0.04,
                     rheology_interval=0.01)
    assert run.attrs["meta"]["jammed_starts"] == [0]  # start 0 jams in its 4th interval
    assert len(run.frames) == 2


def test_run_file_predating_a_field_reads_back_with_its_legacy_value(tmp_path):
    """A run written before SimConfig.spring_dt_fraction existed (its config_json lacks the
    field) was made with the old time-step rule: it reads back as spring_dt_fraction=None (not
    today's default) and the cache reuses it under its old key instead of calling it foreign."""
    import h5py

    from fcn_gnn.io import read_run
    from fcn_gnn.sample import ensure_dataset

    cfg = SimConfig(n_particles=24, phi=0.6, stress=10.0, spring_dt_fraction=None)
    kw = dict(progress=False, warmup_strain=0.02, frame_interval=0.01, rheology_interval=0.01)
    (path,) = ensure_dataset(cfg, "steady", 2, [0], tmp_path, **kw)
    with h5py.File(path, "r+") as f:  # make it look like a file of the earlier format
        d = json.loads(f.attrs["config_json"])
        del d["spring_dt_fraction"]
        f.attrs["config_json"] = json.dumps(d, sort_keys=True)
        if "spring_dt_fraction" in f.attrs:
            del f.attrs["spring_dt_fraction"]
        for k in ("dataset_sha256", "header_sha256"):  # an earlier file has no content hashes
            del f.attrs[k]
    assert read_run(path).config.spring_dt_fraction is None
    mtime = path.stat().st_mtime_ns
    assert ensure_dataset(cfg, "steady", 2, [0], tmp_path, **kw) == [path]
    assert path.stat().st_mtime_ns == mtime  # reused, not resampled


def test_run_file_predating_an_inert_field_is_reused(tmp_path):
    """A mu_r = 0 run written before SimConfig.rolling_springs existed reads back with the legacy
    "explicit", which differs from today's "auto" but does nothing without rolling springs: the
    cache reuses it (same key, same config as the cache sees it) instead of calling it foreign."""
    import h5py

    from fcn_gnn.io import read_run
    from fcn_gnn.sample import ensure_dataset

    cfg = SimConfig(n_particles=24, phi=0.6, stress=10.0, mu_r=0.0)
    assert cfg.rolling_springs == "auto"
    kw = dict(progress=False, warmup_strain=0.02, frame_interval=0.01, rheology_interval=0.01)
    (path,) = ensure_dataset(cfg, "steady", 2, [0], tmp_path, **kw)
    with h5py.File(path, "r+") as f:
        d = json.loads(f.attrs["config_json"])
        del d["rolling_springs"]
        f.attrs["config_json"] = json.dumps(d, sort_keys=True)
        if "rolling_springs" in f.attrs:
            del f.attrs["rolling_springs"]
        for k in ("dataset_sha256", "header_sha256"):  # an earlier file has no content hashes
            del f.attrs[k]
    assert read_run(path).config.rolling_springs == "explicit"
    mtime = path.stat().st_mtime_ns
    assert ensure_dataset(cfg, "steady", 2, [0], tmp_path, **kw) == [path]
    assert path.stat().st_mtime_ns == mtime
    # with rolling springs the field matters: such a file would be foreign
    assert (sampling_key(cfg.replace(mu_r=0.1), "steady", 2, **STEADY)
            != sampling_key(cfg.replace(mu_r=0.1, rolling_springs="explicit"), "steady", 2,
                            **STEADY))
