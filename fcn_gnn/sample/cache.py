"""The run cache: ``cache_dir/<key>/seed_<s>.h5``, ``key`` = :func:`sampling_key`.

The key hashes (:func:`fcn_gnn.keys.content_digest`) the config without its seed
(:func:`fcn_gnn.keys.config_content`), the sampling spec (:meth:`SamplingSpec.relevant`), the
``fcn_env`` version and the file format version; ``cache_dir/<key>/sampling.json`` holds the
hashed content.  :func:`ensure_dataset` reuses a complete file after reading it back and
checking it, samples an incomplete or stale one again, and raises on a corrupt one (or, with
``on_corrupt="regenerate"``, moves it aside to ``*.corrupt`` and samples it again); a lock file
serialises concurrent samplers of the same run; a run being sampled is checkpointed
(:class:`fcn_gnn.sample.record.Checkpointer`) and resumes from there.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
from pathlib import Path

import numpy as np

import fcn_env
from fcn_common.fileio import atomic_write_text
from fcn_env.config import SimConfig
from fcn_gnn.io import (
    FORMAT_VERSION,
    DatasetError,
    IncompleteRunError,
    StaleRunError,
    read_run,
    write_run,
)
from fcn_gnn.keys import config_content, content_digest, same_config
from fcn_gnn.sample.modes import episode_protocol, run_spec
from fcn_gnn.sample.record import Checkpointer
from fcn_gnn.sample.spec import SamplingSpec, make_spec

__all__ = ["ensure_dataset", "key_content", "run_path", "sampling_key"]

log = logging.getLogger(__name__)

_UNUSABLE_HINT = ("Delete the file, or have it moved aside and sampled again: "
                  "on_corrupt='regenerate' (command lines: python -m fcn_gnn.sample ... "
                  "on_corrupt=regenerate; python -m fcn_gnn.train or python -m fcn_gnn.study "
                  "NAME ... data.on_corrupt=regenerate)")


def key_content(cfg: SimConfig, spec: SamplingSpec) -> dict:
    """What a cache key hashes (and ``sampling.json`` holds)."""
    return {"config": config_content(cfg), "sampling": spec.relevant(),
            "fcn_env_version": fcn_env.__version__, "format_version": FORMAT_VERSION}


def sampling_key(sim_config: SimConfig, mode: str, n_frames: int, **mode_kwargs) -> str:
    """Hex hash identifying a dataset: the config without its seed, the sampling spec, the
    fcn_env version and the file format version (numbers of float fields as floats:
    :func:`fcn_gnn.keys.canonical_sim`)."""
    return content_digest(key_content(sim_config, make_spec(mode, n_frames, mode_kwargs)))


def run_path(cache_dir, sim_config: SimConfig, mode: str, n_frames: int, seed: int,
             **mode_kwargs) -> Path:
    """Where :func:`ensure_dataset` keeps the run of ``seed``."""
    key = sampling_key(sim_config, mode, n_frames, **mode_kwargs)
    return Path(cache_dir) / key / f"seed_{int(seed)}.h5"


@contextlib.contextmanager
def _locked(path: Path):
    lock = path.with_name(path.name + ".lock")
    with open(lock, "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _check_cached(path: Path, cfg: SimConfig, spec: SamplingSpec, verify: str) -> None:
    run = read_run(path, frames=(verify == "full"))
    meta = run.attrs.get("meta", {})
    if not same_config(run.config, cfg):  # e.g. rolling_springs at mu_r = 0 is inert
        raise DatasetError(f"{path}: holds config {run.config}, expected {cfg} (a foreign file "
                           "in the cache directory?)")
    if meta.get("sampling") != spec.relevant():
        raise DatasetError(f"{path}: sampled with {meta.get('sampling')}, expected "
                           f"{spec.relevant()}")
    # a start with a slow episode that resumed would have stopped there under another
    # confirmation (the criterion alone), so it is as stale as one that jammed
    resumed = any(r.get("n_resumed_episodes") for r in meta.get("arrest_starts", []))
    if (meta.get("jammed") or meta.get("jammed_starts") or resumed) \
            and run.config.jam_confirm_windows != cfg.jam_confirm_windows:
        # a start that stopped on a candidate arrest might have flowed on: sample it again
        raise StaleRunError(f"{path}: shear-jammed under jam_confirm_windows="
                            f"{run.config.jam_confirm_windows} (this config confirms an arrest "
                            f"over {cfg.jam_confirm_windows} windows)")


def _reusable(path: Path, cfg, spec, verify: str, on_corrupt: str) -> bool:
    """Whether the cached ``path`` is usable; an incomplete or stale one is removed, a corrupt
    one raises or (``on_corrupt="regenerate"``) is moved aside."""
    if not path.exists():
        return False
    try:
        _check_cached(path, cfg, spec, verify)
        return True
    except (IncompleteRunError, StaleRunError) as e:
        log.warning("%s; sampling it again", e)
        path.unlink()
    except DatasetError as e:
        if on_corrupt == "raise":
            raise DatasetError(f"cached run is unusable: {e}. {_UNUSABLE_HINT}") from e
        bad = path.with_name(path.name + ".corrupt")
        log.warning("%s; moving it to %s and sampling again", e, bad)
        os.replace(path, bad)
    return False


def _check_arguments(sim_config, on_corrupt: str, verify: str) -> None:
    if not isinstance(sim_config, SimConfig):
        raise TypeError(f"sim_config must be a fcn_env.SimConfig, got {type(sim_config).__name__}")
    if on_corrupt not in ("raise", "regenerate"):
        raise ValueError(f"on_corrupt={on_corrupt!r} is not supported; allowed: "
                         "['raise', 'regenerate']")
    if verify not in ("full", "header"):
        raise ValueError(f"verify={verify!r} is not supported; allowed: ['full', 'header']")


def _seed_list(seeds) -> list[int]:
    if isinstance(seeds, (int, np.integer)):
        seeds = [int(seeds)]
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"seeds={seeds!r} must be a non-empty list of distinct integers >= 0")
    return seeds


def ensure_dataset(sim_config: SimConfig, mode: str, n_frames: int, seeds, cache_dir,
                   progress: bool = True, on_corrupt: str = "raise", verify: str = "full",
                   checkpoint_seconds: float = 60.0, **mode_kwargs) -> list[Path]:
    """Make sure ``cache_dir/<key>/seed_<s>.h5`` exists and is complete for every seed;
    return the paths (in the order of ``seeds``).

    Args:
        sim_config: the condition; its ``seed`` is replaced by each of ``seeds``.
        mode, n_frames, **mode_kwargs: see :func:`fcn_gnn.sample.sample_run`.
        on_corrupt: ``"raise"`` (default): an existing unreadable/inconsistent file raises
            :class:`DatasetError` naming it; ``"regenerate"``: it is renamed ``*.corrupt``
            and sampled again.
        verify: ``"full"`` reads every cached file back completely (checksums included);
            ``"header"`` only its attributes.
        checkpoint_seconds: wall time between checkpoints of a run being sampled.
    """
    _check_arguments(sim_config, on_corrupt, verify)
    spec = make_spec(mode, n_frames, mode_kwargs)
    if spec.mode == "episode":
        episode_protocol(sim_config, spec)  # a bad protocol fails before anything is sampled
    seeds = _seed_list(seeds)
    content = key_content(sim_config, spec)
    key = content_digest(content)
    d = Path(cache_dir) / key
    d.mkdir(parents=True, exist_ok=True)
    info = d / "sampling.json"
    if not info.exists():
        atomic_write_text(info, json.dumps(content, indent=2, sort_keys=True))
    paths = []
    for s in seeds:
        cfg = sim_config.replace(seed=s)
        path = d / f"seed_{s}.h5"
        with _locked(path):
            if _reusable(path, cfg, spec, verify, on_corrupt):
                log.info("reusing %s", path)
            else:
                ckpt = Checkpointer(path, checkpoint_seconds)
                run = run_spec(cfg, spec, progress, ckpt)
                meta = dict(run.attrs["meta"], sampling_key=key)
                write_run(path, cfg, run.frames, run.rheology, meta, complete=True)
                ckpt.clear()
                log.info("wrote %s (%d frames, %.1f CPU s)", path, len(run.frames),
                         meta["cpu_time"])
        paths.append(path)
    return paths
