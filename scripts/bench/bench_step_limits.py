"""Which limit sets the time step near jamming, and what disp_max costs there.

The phi = 0.80 scene of ``scripts/bench/bench_springs.py`` (N = 400, sigma/sigma0 = 10, mu_s = 0.5,
CLM, kn = 1e4, packing seed 12) is sheared with the default stepping (implicit tangential
springs, disp_max 1e-3) for ``--warmup`` strain (2 by default: the first unit of strain flows
easily, eta_r ~ 470, the second reaches the dense, jam-prone state, eta_r ~ 1200).  From that
one state every ``--disp-max`` shears ``--strain``; for each the table gives CPU-s per strain,
steps per strain, factorisations per step, eta_g over the window and the share of steps each
limit bound (``Simulator.step_limits``).  With ``--no-slip`` the same is repeated with the slip
speed of sliding contacts left out of the step criterion (a probe of that criterion, not an
option of the simulator).

eta_g of one window from one state is a trajectory statistic, not a converged viscosity
(docs/convergence.md has those, over independent starts).

Writes ``docs/bench/step_limits.json`` and ``docs/bench/sections/07_step_limits.md``.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_step_limits.py --no-slip
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import SimConfig, Simulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts" / "bench"))  # bench_springs
from bench_springs import REFERENCE  # noqa: E402

#: bench_springs' reference scene at phi = 0.80, packing seed 12
SCENE = {**REFERENCE, "phi": 0.80, "seed": 12}


def warm_state(warmup: float, cache: Path) -> tuple[dict, dict]:
    """The state after ``warmup`` strain (kept in ``cache``: the warm-up is the dear part)."""
    if cache.is_file():
        sim = Simulator.load(cache)
        if abs(sim.strain - warmup) < 1e-9:
            return sim.state_dict(), json.loads(cache.with_suffix(".json").read_text())
    sim = Simulator(SimConfig(**SCENE, disp_max=1e-3))
    c0, t0 = time.process_time(), sim.time
    while sim.strain < warmup - 1e-12 and not sim.jammed:  # in units of strain
        sim.advance(strain=min(1.0, warmup - sim.strain))
    info = dict(warmup=warmup, cpu_s=time.process_time() - c0, jammed=bool(sim.jammed),
                eta_g=sim.target_stress * (sim.time - t0) / sim.strain)
    cache.parent.mkdir(parents=True, exist_ok=True)
    sim.save(cache)
    atomic_write_text(cache.with_suffix(".json"), json.dumps(info))
    return sim.state_dict(), info


def shear(state: dict, disp_max: float, strain: float, slip: bool = True) -> dict:
    sim = Simulator(SimConfig(**SCENE, disp_max=disp_max))
    sim.load_state_dict({**state, "simulator": {**state["simulator"],
                                                "config": json.dumps(sim.config.to_dict())}})
    if not slip:  # probe: the slip speed of sliding contacts no longer limits the step
        sim.use_policy(dataclasses.replace(sim.policy, slip_limit=False))
    f0, n0, t0, g0 = sim.solver.n_factor, sim.steps, sim.time, sim.strain
    c0 = time.process_time()
    sim.advance(strain=strain)
    cpu = time.process_time() - c0
    dg, n = sim.strain - g0, sim.steps - n0
    return dict(disp_max=disp_max, slip_limit=slip, cpu_s_per_strain=cpu / dg,
                steps_per_strain=n / dg, factors_per_step=(sim.solver.n_factor - f0) / max(n, 1),
                eta_g=sim.target_stress * (sim.time - t0) / dg, jammed=bool(sim.jammed),
                step_limits={k: v / max(n, 1) for k, v in sorted(sim.step_limits.items())})


def markdown(out: dict) -> str:
    w = out["warm"]
    lines = [
        "## Time-step limits near jamming (φ = 0.80)",
        "",
        f"`{out['command']}` ({out['date']}, load {out['load_before']:.1f} → "
        f"{out['load_after']:.1f}).  Scene: N = 400, φ = 0.80, σ/σ0 = 10, μs = 0.5, CLM, "
        f"kn = 1e4, seed 12; implicit springs.  Warm-up {w['warmup']:g} strain at disp_max 1e-3 "
        f"(η_g {w['eta_g']:.0f} over it, {w['cpu_s']:.0f} CPU-s); then {out['strain']:g} "
        "strain per row from that one state.  η_g of one window is a trajectory statistic, "
        "not a converged viscosity (docs/convergence.md).",
        "",
        "| disp_max | slip speed limits dt | CPU-s/strain | steps/strain | factorisations/step "
        "| η_g | binding limit (share of steps) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in out["rows"]:
        lim = ", ".join(f"{k} {v:.2f}" for k, v in r["step_limits"].items() if v >= 0.005)
        lines.append(f"| {r['disp_max']:g} | {'yes' if r['slip_limit'] else 'no (probe)'} | "
                     f"{r['cpu_s_per_strain']:.0f} | {r['steps_per_strain']:.0f} | "
                     f"{r['factors_per_step']:.2f} | {r['eta_g']:.0f} | {lim} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument("--strain", type=float, default=0.1)
    ap.add_argument("--disp-max", nargs="+", type=float, default=[2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3])
    ap.add_argument("--no-slip", action="store_true",
                    help="also run disp_max 5e-4, 1e-3, 2e-3 without the slip-speed limit")
    ap.add_argument("--state-cache", default=str(ROOT / "data" / "bench" / "phi080_warm.h5"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "step_limits.json"))
    a = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    state, warm = warm_state(a.warmup, Path(a.state_cache))
    rows = []
    runs = [(dm, True) for dm in a.disp_max]
    if a.no_slip:
        runs += [(dm, False) for dm in (5e-4, 1e-3, 2e-3)]
    for dm, slip in runs:
        rows.append(shear(state, dm, a.strain, slip))
        print({k: (float(f"{v:.4g}") if isinstance(v, float) else v)
               for k, v in rows[-1].items()}, flush=True)
    out = dict(scene=SCENE, warm=warm, strain=a.strain, rows=rows, load_before=load0,
               load_after=os.getloadavg()[0],
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command=" ".join(["python scripts/bench/bench_step_limits.py",
                                 *(sys.argv[1:] if argv is None else argv)]))
    atomic_write_text(Path(a.out), json.dumps(out, indent=1))
    md = markdown(out)
    atomic_write_text(ROOT / "docs" / "bench" / "sections" / "07_step_limits.md", md)
    print(md)


if __name__ == "__main__":
    main()
