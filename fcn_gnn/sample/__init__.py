"""Sample the simulator into HDF5 run files, cached by a hash of the sampling config.

Modes
-----
``steady``
    One packing (seed = the config's ``seed``) sheared under the configured stress by
    ``warmup_strain``, then a frame every ``frame_interval`` of strain until ``n_frames``
    frames are written (frame 0 at ``warmup_strain``).
``transient``
    ``n_frames`` independent starts: start ``k`` builds a fresh packing with seed
    ``start_seed(config.seed, k)``, shears it from rest to ``target_strain`` and contributes
    one frame (the paper's training set at strain 0.04 is of this kind).
``strains``
    ``n_frames`` independent starts (seeds as in ``transient``), each sheared from rest
    through the sorted list ``strains`` (whole multiples of ``rheology_interval``), with a
    frame at every listed strain; at every listed strain >= ``steady_from`` also
    ``frames_after`` further frames spaced by ``frame_interval`` (the steady state changes
    slowly, so a few frames per start there are nearly independent samples and 80 test graphs
    need fewer starts).  A start that shear-jams stops there (``meta["jammed_starts"]``).
    Frames carry their strain, so a consumer selects the frames of one listed strain.
``episode``
    One episode of the Gymnasium env ``fcn_env/ShearSuspension-v0`` (:mod:`fcn_gnn.episodes`):
    ``reset(seed=s, options={"packing_seed": s})`` for run seed ``s`` (the packing of the other
    modes' run seed ``s``), then steps of ``strain_per_step = rheology_interval`` whose
    actions (the target stress sigma/sigma0) follow ``protocol`` (a
    :class:`fcn_gnn.episodes.Protocol`: constant, step, ramp or oscillation in strain); frames
    as in ``steady`` (the first at ``warmup_strain``, then every ``frame_interval``), built
    from the env's step ``info`` and the state its observation graph comes from.  With a
    constant protocol at the config's stress it writes the same frames as ``steady`` with the
    same seed (``tests/test_episodes.py``).  ``meta["frame_target_stress"]`` holds the
    target stress each frame was sheared under; the rheology adds ``target_stress``.
``arrest``
    The frictional contact network of a shear-jammed state (issue 19 section 2): one start per
    run (``n_frames = 1``), from the packing of the run seed, sheared under the config's stress
    until the arrest is *confirmed* (``Simulator.advance`` stops on it: a candidate window and
    ``jam_confirm_windows`` more, ``fcn_env.arrest``) or until ``max_strain``.  An arrested
    start writes ONE frame: the configuration at confirmed arrest, observed like any frame
    (:func:`frame_from_sim`).  A start still flowing (or with a candidate not yet confirmed) at
    ``max_strain`` writes no frame: it is a flowing start of the condition, recorded as such
    (``meta["arrest_starts"]``).  The arrested state is static (``tests/test_arrested_states.py``:
    shearing on for several windows moves no particle by more than 1e-6 a and changes no
    label), so nothing is gained by waiting longer.  Resumable like ``steady`` (``.simckpt``).

Every mode records per start, in ``meta["arrest_starts"]``, the arrest state at the start's end
(``state``: ``"flowing"``, ``"candidate"`` or ``"arrested"``), ``strain_at_arrest`` (None unless
arrested), ``strain_end``, ``packing_seed``, ``start`` (index in the run) and the slow episodes
that resumed (``n_resumed_episodes``, ``resumed_episodes`` as ``[start strain, end strain]``).

All record a rheology series every ``rheology_interval`` of strain: ``strain`` and ``time``
at the end of the interval, ``shear_rate`` (the interval mean, strain/time) and ``eta_r``
(stress over that mean), ``Z`` and ``Z_mu`` (at the end of the interval), ``substeps``;
transient runs add ``start`` (the start index).
``frame_interval`` and ``warmup_strain`` must be whole multiples of ``rheology_interval``.

Cache and resumption (:func:`ensure_dataset`)
---------------------------------------------
``cache_dir/<key>/seed_<k>.h5`` with ``key`` = :func:`sampling_key` (a hash of the full
config except its seed, the mode and its parameters, ``n_frames``, the ``fcn_env`` version
and the file format version; ``cache_dir/<key>/sampling.json`` holds the hashed content).
A complete file is reused after it has been read back and checked; an incomplete one (never
written by this sampler under the final name, but possible from other writers) is sampled
again; a corrupt one raises a
:class:`fcn_gnn.io.DatasetError` (or, with ``on_corrupt="regenerate"``, is moved aside to
``*.corrupt`` and sampled again).  While a run is sampled the sampler checkpoints every
``checkpoint_seconds`` into ``seed_<k>.h5.partial`` (the frames so far, ``complete=False``)
and, in steady and episode modes, ``seed_<k>.h5.simckpt`` (``Simulator.save``; an episode
resumes through the env's ``reset(options={"checkpoint": ...})``); an interrupted run
resumes from there and gives the same file as an uninterrupted one.  The final file is
written atomically; a lock file serialises concurrent samplers of the same run.

Files of the package: :mod:`~fcn_gnn.sample.spec` (the modes' parameters, ``SamplingSpec``),
:mod:`~fcn_gnn.sample.modes` (the loops), :mod:`~fcn_gnn.sample.record` (frames, rheology,
arrest records, checkpoints), :mod:`~fcn_gnn.sample.cache` (keys, ``ensure_dataset``),
:mod:`~fcn_gnn.sample.cli` (``python -m fcn_gnn.sample``, Hydra); the hash itself is
:func:`fcn_gnn.keys.content_digest`.
"""

from __future__ import annotations

from fcn_gnn.sample.cache import ensure_dataset, run_path, sampling_key
from fcn_gnn.sample.cli import SampleConfig
from fcn_gnn.sample.modes import sample_run
from fcn_gnn.sample.record import arrest_record, frame_from_sim
from fcn_gnn.sample.spec import MODES, SamplingSpec, start_seed

__all__ = ["MODES", "SampleConfig", "SamplingSpec", "arrest_record", "ensure_dataset",
           "frame_from_sim", "run_path", "sample_run", "sampling_key", "start_seed"]
