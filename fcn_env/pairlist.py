"""The Verlet pair list as one object: pairs, keys, displacement since the last build,
staleness, rebuild (with the transfer of the spring stretches), and the per-pair work arrays of
its sparse pattern.

A pair (i < j) is listed when ``r_ij < (a_i + a_j)(1 + lub_max_gap/2) + skin``
(:func:`fcn_env.neighbors.find_pairs`).  The list stays valid while no pair can have crossed the
skin (:func:`fcn_env.neighbors.list_is_stale`: twice the largest non-affine displacement since
the build plus the affine change ``|d strain| * r_list``).  Rebuilding carries the tangential
and rolling spring stretches (``xi``, ``psi``, units of a) of pairs present before and after
by their key ``i * N + j`` and makes the sparse pattern of the resistance matrix.  The
stretches themselves belong to the simulation's state (:class:`fcn_env.state.SimState`): the
list takes them at a rebuild and returns them on its new pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcn_env import contacts, hydro
from fcn_env.geometry import wrap_positions
from fcn_env.neighbors import find_pairs, list_is_stale

__all__ = ["PairList", "PairBuffers"]


@dataclass
class PairBuffers:
    """Work arrays of one evaluation on a pattern (reused from step to step).

    ``data``: values of the resistance matrix (CSC on the pattern); ``F_E`` (3N) strain forcing
    at rate 1; ``F_C`` (3N) contact forces and torques; per pair: ``coef`` (m, 7) lubrication
    coefficients, ``fn`` normal force magnitude, ``ft`` tangential force on i, ``fr`` rolling
    quasi-force, ``cstate`` contact state, ``rcap`` rolling-at-cap flag, ``slip`` and ``roll``
    stretch rates, ``flub`` lubrication force on i.
    """

    data: np.ndarray
    F_E: np.ndarray
    F_C: np.ndarray
    coef: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    fr: np.ndarray
    cstate: np.ndarray
    rcap: np.ndarray
    slip: np.ndarray
    roll: np.ndarray
    flub: np.ndarray

    @classmethod
    def empty(cls, n, m, nnz):
        return cls(data=np.zeros(nnz), F_E=np.zeros(3 * n), F_C=np.zeros(3 * n),
                   coef=np.zeros((m, 7)), fn=np.zeros(m), ft=np.zeros((m, 2)),
                   fr=np.zeros((m, 2)), cstate=np.zeros(m, dtype=np.int8),
                   rcap=np.zeros(m, dtype=np.int8), slip=np.zeros((m, 2)),
                   roll=np.zeros((m, 2)), flub=np.zeros((m, 2)))


class PairList:
    """Pairs within the lubrication range plus a skin (the rows of the state's stretches).

    Parameters: ``radii`` (N,), ``box`` (Lx, Ly), ``lub_max_gap`` (reduced-gap range of the
    interactions), ``skin`` (units of a).
    """

    def __init__(self, radii, box, lub_max_gap, skin):
        self.radii = radii
        self.n = len(radii)
        self.Lx, self.Ly = float(box[0]), float(box[1])
        self.lub_max_gap = float(lub_max_gap)
        self.skin = float(skin)
        #: largest centre distance the list holds
        self.r_list = 2.0 * radii.max() * (1.0 + 0.5 * lub_max_gap) + skin
        self.pairs = np.zeros((0, 2), dtype=np.int64)
        self.keys = np.zeros(0, dtype=np.int64)
        self.disp = np.zeros((self.n, 2))
        self.strain_at_build = 0.0

    # ------------------------------------------------------------------ staleness and rebuild
    def stale(self, strain) -> bool:
        """True when some pair may have crossed the skin since the last build."""
        d = np.sqrt((self.disp**2).sum(axis=1).max()) if self.n else 0.0
        return list_is_stale(d, strain - self.strain_at_build, self.r_list, self.skin)

    def rebuild(self, pos, strain, shift, xi, psi):
        """Wrap ``pos`` in place, find the pairs, and return the stretches ``xi``, ``psi`` (m, 2)
        of the old pairs carried over by key onto the new ones (zero for new pairs)."""
        wrap_positions(pos, self.Lx, self.Ly, shift)
        pairs = find_pairs(pos, self.radii, (self.Lx, self.Ly), shift, self.lub_max_gap,
                           skin=self.skin)
        keys = pairs[:, 0] * self.n + pairs[:, 1]
        xi_new = np.zeros((len(pairs), 2))
        psi_new = np.zeros((len(pairs), 2))
        contacts.transfer_springs(self.keys, xi, psi, keys, xi_new, psi_new)
        self.pairs, self.keys = pairs, keys
        self.install(pairs, strain)
        return xi_new, psi_new

    def install(self, pairs, strain):
        """Pattern and work arrays for ``pairs``; the displacement count restarts at 0."""
        (self.indptr, self.indices, self.loc_ii, self.loc_ij,
         self.loc_ji) = hydro.build_pattern(self.n, pairs)
        self.buf = PairBuffers.empty(self.n, len(pairs), len(self.indices))
        self.disp = np.zeros((self.n, 2))
        self.strain_at_build = strain

    def add_displacement(self, U, dt):
        """Count the non-affine displacement ``U dt`` (U: 3N generalized velocities)."""
        self.disp[:, 0] += U[0::3] * dt
        self.disp[:, 1] += U[1::3] * dt

    # ------------------------------------------------------------------ state
    def state_dict(self, xi, psi) -> dict:
        """The list's checkpoint piece, with the stretches ``xi``, ``psi`` on its pairs
        (copies)."""
        return {"pairs": self.pairs.copy(), "xi": xi.copy(), "psi": psi.copy(),
                "displacement": self.disp.copy(),
                "strain_at_build": float(self.strain_at_build)}

    def load_state_dict(self, state: dict) -> tuple[np.ndarray, np.ndarray]:
        """Restore :meth:`state_dict` output and return its stretches ``(xi, psi)``; raises
        ValueError naming the bad entry (pair indices outside ``0 <= i < j < N``, unsorted
        pairs, wrong shapes, non-finite values)."""
        n = self.n
        pairs = np.asarray(state["pairs"])
        if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.dtype.kind not in "iu":
            raise ValueError(f"pairlist.pairs has shape {pairs.shape} and dtype {pairs.dtype}, "
                             "expected (m, 2) integers")
        pairs = pairs.astype(np.int64)
        m = len(pairs)
        if m and (pairs.min() < 0 or pairs.max() >= n or np.any(pairs[:, 0] >= pairs[:, 1])):
            bad = np.nonzero((pairs[:, 0] < 0) | (pairs[:, 1] >= n)
                             | (pairs[:, 0] >= pairs[:, 1]))[0][0]
            raise ValueError(f"pairlist.pairs[{bad}] = {pairs[bad].tolist()}: pair indices must "
                             f"satisfy 0 <= i < j < N = {n}")
        keys = pairs[:, 0] * n + pairs[:, 1]
        if m > 1 and np.any(np.diff(keys) <= 0):
            raise ValueError("pairlist.pairs are not sorted and unique")
        for name, shape in (("xi", (m, 2)), ("psi", (m, 2)), ("displacement", (n, 2))):
            a = np.asarray(state[name])
            if a.shape != shape or a.dtype.kind not in "fiu" or not np.all(np.isfinite(a)):
                raise ValueError(f"pairlist.{name} has shape {a.shape}, expected {shape}, "
                                 "with finite numbers")
        self.pairs, self.keys = pairs, keys
        self.install(pairs, float(state["strain_at_build"]))
        self.disp = np.array(state["displacement"], dtype=np.float64)
        return (np.array(state["xi"], dtype=np.float64),
                np.array(state["psi"], dtype=np.float64))
