"""Command line: shear a suspension and report its rheology.

    python -m fcn_env --phi 0.76 --stress 10 --strain 3 --out fcn.png

Prints eta_r (strain-weighted mean over each interval), Z and Z_mu per interval with a progress
bar, saves the final frictional contact network as a picture and, with ``--checkpoint``, the
final state (resume with ``--resume``).  Any SimConfig field can be given as ``--set name=value``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm.auto import tqdm

from fcn_env.analysis import block_average, steady_state
from fcn_env.config import ConfigError, SimConfig
from fcn_env.render import draw_fcn
from fcn_env.simulator import Simulator
from fcn_env.state import SimulationError


def _value(text):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"None": None, "true": True, "false": False}.get(text, text)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m fcn_env", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=400, help="number of particles (400)")
    ap.add_argument("--phi", type=float, default=0.76, help="area fraction (0.76)")
    ap.add_argument("--stress", type=float, default=10.0, help="imposed sigma/sigma0 (10)")
    ap.add_argument("--strain", type=float, default=3.0, help="total strain (3)")
    ap.add_argument("--interval", type=float, default=0.25, help="report interval in strain")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="any other SimConfig field, e.g. --set mu_s=1.0")
    ap.add_argument("--out", default="fcn.png", help="picture of the final FCN ('' = none)")
    ap.add_argument("--checkpoint", default="", help="save the final state here (HDF5)")
    ap.add_argument("--resume", default="", help="continue from a checkpoint")
    return ap


def _simulator(args) -> Simulator:
    """The checkpoint to resume, or a new packing of the arguments' config."""
    if args.resume:
        return Simulator.load(args.resume)
    extra = {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        extra[k] = _value(v)
    cfg = SimConfig.from_dict(dict(n_particles=args.n, phi=args.phi, stress=args.stress,
                                   seed=args.seed, **extra))
    t0 = time.perf_counter()
    sim = Simulator(cfg)
    print(f"packed N={cfg.n_particles} at phi={cfg.phi} in "
          f"{time.perf_counter() - t0:.1f} s; box {sim.Lx:.2f} x {sim.Ly:.2f} a, "
          f"kn={sim.kn:g} F0/a", flush=True)
    return sim


def _shear(sim, args, bar) -> dict:
    """Shear in intervals, one line per interval; the rheology series of all of them."""
    n_int = max(1, int(round(args.strain / args.interval)))
    history = {k: [] for k in ("strain", "time", "shear_rate", "eta_r", "Z", "Z_mu")}
    for _ in range(n_int):
        sim.rheology(clear=True)
        r = sim.advance(strain=args.strain / n_int)
        rh = sim.rheology()
        for k, v in rh.items():
            history[k].append(v)
        eta = block_average(rh["strain"], rh["eta_r"], n_blocks=1)[0]
        obs = sim.observe()
        bar.update(args.strain / n_int)
        # a jammed interval has no steady viscosity (sigma / a rate that fell to ~0)
        eta_text = f"{'jammed':>10}" if r["jammed"] else f"{eta:10.2f}"
        tqdm.write(f"{sim.strain:8.3f} {eta_text} {obs.Z:6.2f} {obs.Z_mu:6.2f} {r['steps']:7d}")
        if r["jammed"]:
            tqdm.write("shear-jammed: the shear rate stayed below "
                       f"{sim.config.jam_rate:g} x sigma; stopping")
            break
    return history


def _summary(sim, history) -> None:
    """Mean +- s.e. of eta_r and Z_mu over the second half of the run."""
    series = {k: np.concatenate(v) for k, v in history.items() if v}
    if series and len(series["strain"]) > 1:
        start = series["strain"][0] + 0.5 * (series["strain"][-1] - series["strain"][0])
        st = steady_state(series, start_strain=start, n_blocks=5)
        eta_text = ("none (shear-jammed)" if sim.jammed else
                    f"{st['eta_r'][0]:.2f} ± {st['eta_r'][1]:.2f}")
        print(f"second half (strain > {start:.2f}), mean ± s.e. of 5 blocks: "
              f"eta_r = {eta_text}, Z_mu = {st['Z_mu'][0]:.3f} ± {st['Z_mu'][1]:.3f}")


def _picture(sim, path) -> None:
    """The final frictional contact network, drawn to ``path``."""
    import matplotlib  # the headless backend is chosen before pyplot loads, only for a picture

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obs = sim.observe()
    st = sim.state
    fig, ax = plt.subplots(figsize=(6, 6 * st.box[1] / st.box[0]))
    draw_fcn(st.positions, st.radii, st.box, st.shift, obs.contact_pairs,
             obs.edge_labels, node_labels=obs.node_labels, ax=ax,
             title=f"phi={sim.config.phi}, sigma/sigma0={sim.target_stress:g}, "
                   f"strain={sim.strain:.2f}, Z_mu={obs.Z_mu:.2f}")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    print(f"picture: {path}")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        sim = _simulator(args)
    except (ConfigError, SimulationError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{'strain':>8} {'eta_r':>10} {'Z':>6} {'Z_mu':>6} {'steps':>7}")
    bar = tqdm(total=args.strain, unit="strain", bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} "
               "strain [{elapsed}<{remaining}]", leave=False)
    cpu = time.process_time()
    try:
        history = _shear(sim, args, bar)
    except SimulationError as e:
        bar.close()
        print(f"error: {e}", file=sys.stderr)
        return 3
    bar.close()
    print(f"{sim.steps} steps, {time.process_time() - cpu:.1f} CPU s")
    _summary(sim, history)
    if args.checkpoint:
        sim.save(args.checkpoint)
        print(f"checkpoint: {args.checkpoint}")
    if args.out:
        _picture(sim, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
