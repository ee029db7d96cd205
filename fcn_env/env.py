"""Gymnasium environment: a sheared 2D dense suspension under an imposed shear stress."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fcn_env.config import ConfigError, SimConfig
from fcn_env.env_reset import checked_options, from_state, load_checkpoint, real_value
from fcn_env.graph import GraphObs, GraphSpec, edge_contact_states
from fcn_env.observables import edge_labels
from fcn_env.simulator import Simulator

__all__ = ["REWARDS", "ShearSuspensionEnv", "default_action_bounds"]

_RAGGED_KEYS = ("edge_labels", "contact_state", "contact_pairs", "contact_states",
                "normal_forces", "tangential_forces")
_SIM_FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig))


def default_action_bounds(stress: float) -> tuple[float, float]:
    """The default action range ``(stress/10, 10 stress)`` (sigma/sigma0) of an env made with
    the target ``stress``: the automatic spring constant scales with ``stress``, so overlaps
    stay small in this range."""
    return float(stress) / 10.0, float(stress) * 10.0


def _reward_zero(env, action, info) -> float:
    return 0.0


def _reward_target_viscosity(env, action, info) -> float:
    """``-|log(eta_r / target_eta_r)|``, capped at -10 (a jammed sample scores -10)."""
    eta = info["eta_r"]
    if info["jammed"] or not np.isfinite(eta) or eta <= 0:
        return -10.0
    return float(-min(abs(math.log(eta / env.target_eta_r)), 10.0))


#: named reward tasks: ``reward=NAME``
REWARDS: dict[str, Callable] = {
    "zero": _reward_zero,
    "target_viscosity": _reward_target_viscosity,
}


def _reward(reward) -> tuple[str, Callable]:
    """``(name, reward function)`` of the ``reward`` argument: None (``"zero"``), a key of
    :data:`REWARDS`, or a callable ``reward(env, action, info) -> float``."""
    if reward is None:
        reward = "zero"
    if isinstance(reward, str):
        if reward not in REWARDS:
            raise ValueError(
                f"reward={reward!r} is not a known task; allowed: {sorted(REWARDS)} or a "
                "callable reward(env, action, info) -> float")
        return reward, REWARDS[reward]
    if callable(reward):
        return getattr(reward, "__name__", "custom"), reward
    raise ValueError(f"reward={reward!r} must be None, a task name {sorted(REWARDS)} "
                     "or a callable")


class ShearSuspensionEnv(gym.Env):
    r"""A 2D dense non-Brownian suspension (LF-DEM) in simple shear under imposed stress.

    ## Description

    ``N`` bidisperse disks (radii 1 and ``size_ratio``) in a Lees-Edwards periodic box at
    area fraction ``phi``, with Stokes drag, pairwise lubrication and frictional contacts
    (Critical Load Model).  Each step imposes a shear stress :math:`\sigma/\sigma_0` (the
    action) and advances the strain by ``strain_per_step``; the simulator takes as many
    adaptive sub-steps as it needs.  The observation is the particle graph: one node per
    disk and one edge per pair within the lubrication range (both directions), the input of
    frictional-contact-network (FCN) predictors.

    ## Action Space

    ``Box(stress_low, stress_high, (1,), float32)``: the target shear stress
    :math:`\sigma_{xy}/\sigma_0` of the next step.  The defaults are ``stress/10`` and
    ``10*stress`` (the automatic spring constant scales with the configured ``stress``, so
    overlaps stay small in this range).  An action outside the box raises ``ValueError``
    (wrap with ``gymnasium.wrappers.ClipAction`` to clip instead).

    ## Observation Space

    ``Graph(node_space=Box(shape=(F,)), edge_space=Box(shape=(E,)))``, float32, built by
    :func:`fcn_env.graph.build_graph` (see that module for the exact layout):

    * nodes (N, F): ``node_features="radius"`` -> ``[a_i]``; ``"radius+coordination"`` ->
      ``[a_i, number of geometric contacts]``.
    * edge_links (2m, 2) int64, (source, target): every pair with reduced gap
      ``xi = 2h/(a_i+a_j) < edge_max_gap`` (default: the lubrication range
      ``lub_max_gap``), rows ``0..m-1`` with ``i < j`` and rows ``m..2m-1`` reversed.
    * edges (2m, E): ``edge_features="paper"`` -> ``[r, dx, dy, sin(theta), cos(theta)]``,
      ``(dx, dy) = r_target - r_source`` (Lees-Edwards minimum image), ``theta`` the angle to
      the flow direction x; ``"paper+gap"`` adds the surface gap ``h`` (negative = overlap);
      ``"paper+xi"`` the reduced gap.

    With ``obs_noise = sigma > 0`` the graph is built from the positions plus Gaussian noise of
    standard deviation ``sigma`` (units of a, each coordinate; microscopy-like inputs,
    :func:`fcn_env.graph.noisy_positions`, drawn from ``self.np_random``, so a seeded reset
    reproduces it); the labels in ``info`` stay those of the clean simulation, and a contact
    whose pair is not an edge of the noisy graph has no edge label.

    ## Info

    ``strain``, ``time``, ``shear_rate``, ``stress`` (2x2, :math:`\sigma/\sigma_0`),
    ``target_stress``, ``eta_r`` (NaN once the sample has jammed: it has no steady viscosity),
    ``Z``, ``Z_mu``, ``node_labels`` (N,) int8 (1 = particle
    has a frictional contact), ``edge_labels`` (2m,) int8 aligned with ``edge_links``
    (1 = the pair is in frictional contact), ``contact_state`` (2m,) int8 aligned with
    ``edge_links`` (0 none, 1 frictionless, 2 sticking, 3 sliding), the simulator's
    ``contact_pairs`` (M, 2), ``contact_states`` (M,), ``normal_forces`` (M,),
    ``tangential_forces`` (M, 2), ``substeps`` (simulator steps taken), ``jammed`` (arrest
    confirmed), ``arrest_state``, ``n_resumed_episodes`` (see Termination), and
    ``step_Z``, ``step_Z_mu``: Z and Z_mu of the step's last simulator step (its contacts at the
    start of that step; the sampler's rheology records hold these), equal to ``Z``, ``Z_mu``
    unless a contact formed or broke in that step (``Z``, ``Z_mu`` observe the end state).
    With ``wall_time_info=True`` also ``wall_time`` (seconds the step spent in the simulator).
    It is off by default because timings differ between identical runs and Gymnasium's
    ``check_env`` requires identical info for identical seeds; the last step's wall time is
    always available as ``env.unwrapped.last_wall_time``.

    ## Vector environments

    Graph observations do not batch: ``SyncVectorEnv``/``AsyncVectorEnv`` (the latter with
    ``shared_memory=False``) return a tuple of graphs.  Gymnasium's vector envs stack info
    arrays and assume equal shapes across sub-envs, which the per-edge and per-contact entries
    (``edge_labels``, ``contact_state``, ``contact_pairs``, ``contact_states``,
    ``normal_forces``, ``tangential_forces``) do not have; make the envs with
    ``ragged_info="list"`` to get those entries as Python lists (stored per sub-env in an
    object array by the vector env).  Fixed-size entries (``node_labels``, ``stress``,
    scalars) stay numpy in both modes.

    ## Rewards

    ``reward=None`` or ``"zero"``: always 0 (the env is a simulator first).
    ``reward="target_viscosity"``: ``-|log(eta_r / target_eta_r)|`` capped at -10 (and -10
    when jammed): the agent chooses the stress that holds the relative viscosity at
    ``target_eta_r`` (shear thickening makes this non-trivial).
    ``reward=callable``: ``reward(env, action, info) -> float``.

    ## Starting State

    ``reset`` builds a fresh random packing at ``phi``; its seed is drawn from
    ``self.np_random`` (so ``reset(seed=s)`` is reproducible).  ``options`` may carry
    ``{"checkpoint": path}`` (a :meth:`fcn_env.Simulator.save` file, resumed bit-identically
    with its own config).  A checkpoint whose physics differs from the env's config is refused,
    naming each differing field: every SimConfig field counts except
    :data:`fcn_env.checkpoint.CHECKPOINT_FREE_FIELDS` (``seed``, which only picks the initial packing, and the
    cost-only knobs ``skin``, ``solver``, ``refactor_iters``, ``solver_rtol``).
    ``{"checkpoint": path, "adopt_config": True}`` takes the checkpoint's config instead and
    rebuilds the action space (the constructor's bounds, else :func:`default_action_bounds` of
    its ``stress``) and the observation space from it.  The checkpoint's target stress must lie
    in the action space (or give ``stress``).  Or ``{"state": s}`` with ``s`` an object or
    mapping with ``positions``, ``radii``, ``box`` and optional ``angles`` and ``strain`` (or ``shift``), e.g. a ``SimState`` or an
    ``fcn_gnn.io.Frame`` (contact spring stretches restart at zero: use a checkpoint for a
    bit-identical resume), or ``{"packing_seed": k}`` (an integer >= 0) to build the packing
    of ``SimConfig(seed=k)`` instead of a drawn one (the packing a direct
    ``Simulator(config.replace(seed=k))`` starts from; the draw from ``np_random`` still
    happens, so the stream does not depend on the options), and
    ``{"stress": value}`` to change the initial target stress.

    ## Episode End

    * Termination: the sample shear-arrests, if ``terminate_on_jam``: the simulator reports
      ``jammed`` when the mean shear rate stayed below ``jam_rate * stress`` over a window of
      ``jam_strain`` at that rate and over ``jam_confirm_windows`` more windows (fcn_env.arrest).
      A slow episode that flows again within the confirmation does not terminate the episode
      (``info["arrest_state"]`` is ``"candidate"`` while it is being confirmed;
      ``info["n_resumed_episodes"]`` counts the slow episodes that resumed during the step).
    * Truncation: ``max_strain`` reached (if set), or ``max_episode_steps`` through
      ``gymnasium.make`` (a ``TimeLimit`` wrapper).
    * ``step`` after termination or a ``max_strain`` truncation raises
      ``gymnasium.error.ResetNeeded``: call ``reset()`` (vector envs do so by themselves).

    ## Arguments

    ``gymnasium.make("fcn_env/ShearSuspension-v0", **kwargs)`` after ``import fcn_env``:

    * every :class:`fcn_env.SimConfig` field (``n_particles``, ``phi``, ``stress``, ``mu_s``,
      ``mu_r``, ``critical_load``, ...); ``control`` must be ``"stress"``.  Packings are
      seeded from ``reset``: a ``seed`` given here only seeds the first ``reset()`` called
      without one;
    * ``strain_per_step=0.01``; ``stress_low``, ``stress_high`` (action bounds);
    * ``node_features="radius"``, ``edge_features="paper"``, ``edge_max_gap=None``,
      ``obs_noise=0.0`` (units of a);
    * ``reward=None``, ``target_eta_r=100.0``; ``terminate_on_jam=True``; ``max_strain=None``;
    * ``wall_time_info=False``; ``ragged_info="ndarray" | "list"`` (see Vector environments);
    * ``render_mode=None | "rgb_array"``, ``render_size=480`` (pixels).

    Set ``env.unwrapped.predicted_labels`` to an (N,) array to overlay a prediction in
    ``render()`` (misclassified particles in red).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        *,
        strain_per_step: float = 0.01,
        stress_low: float | None = None,
        stress_high: float | None = None,
        render_mode: str | None = None,
        render_size: int = 480,
        node_features: str = "radius",
        edge_features: str = "paper",
        edge_max_gap: float | None = None,
        obs_noise: float = 0.0,
        reward: str | Callable | None = None,
        target_eta_r: float = 100.0,
        terminate_on_jam: bool = True,
        max_strain: float | None = None,
        wall_time_info: bool = False,
        ragged_info: str = "ndarray",
        **sim_fields: Any,
    ):
        unknown = sorted(set(sim_fields) - set(_SIM_FIELDS))
        if unknown:
            raise TypeError(
                f"ShearSuspensionEnv got unknown argument(s) {unknown}; allowed: the SimConfig "
                f"fields {list(_SIM_FIELDS)} and strain_per_step, stress_low, stress_high, "
                "render_mode, render_size, node_features, edge_features, edge_max_gap, "
                "obs_noise, reward, target_eta_r, terminate_on_jam, max_strain, wall_time_info, "
                "ragged_info")
        self._default_seed = sim_fields.get("seed")
        self.config = SimConfig(**sim_fields)
        if self.config.control != "stress":
            raise ConfigError(
                f"ShearSuspensionEnv: control={self.config.control!r} is not supported; the "
                "action is the imposed stress, allowed: 'stress'")
        self.strain_per_step = real_value("strain_per_step", strain_per_step, "must be a "
                                          "finite number > 0 (the strain each step advances)",
                                          above=0.0)
        self._bounds_given = (stress_low, stress_high)
        lo, hi = self._action_bounds(self.config)
        self._edge_max_gap_given = edge_max_gap
        self.edge_max_gap = self._edge_max_gap(self.config)
        self.obs_noise = real_value("obs_noise", obs_noise, "must be a finite number >= 0 "
                                    "(standard deviation of the position noise, units of a)",
                                    above=0.0, or_equal=True)
        #: the observation's graph settings, checked once (fcn_env.graph.GraphSpec)
        self.graph_spec = GraphSpec(node_features, edge_features, self.edge_max_gap,
                                    self.obs_noise)
        self.node_features = node_features
        self.edge_features = edge_features
        self.reward_name, self._reward_fn = _reward(reward)
        self.target_eta_r = real_value("target_eta_r", target_eta_r, "must be a finite number "
                                       "> 0 (the relative viscosity the reward aims at)",
                                       above=0.0)
        self.terminate_on_jam = bool(terminate_on_jam)
        self.max_strain = None if max_strain is None else real_value(
            "max_strain", max_strain, "must be None or a finite number > 0 (the strain that "
            "truncates an episode)", above=0.0)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.wall_time_info = bool(wall_time_info)
        if ragged_info not in ("ndarray", "list"):
            raise ValueError(f"ragged_info={ragged_info!r} is not supported; allowed: "
                             "['ndarray', 'list']")
        self.ragged_info = ragged_info
        self.last_wall_time = 0.0

        self.action_space = spaces.Box(low=np.float32(lo), high=np.float32(hi), shape=(1,),
                                       dtype=np.float32)
        self.observation_space = self._make_observation_space()
        self.sim = None
        self.predicted_labels = None
        self._obs = None
        self._last = None
        #: why the episode ended ("terminated: ..." / "truncated: ..."), None while it runs
        self._ended = None

    def _action_bounds(self, cfg) -> tuple[float, float]:
        """The action range ``(stress_low, stress_high)`` for ``cfg``: the bounds given to the
        constructor, else :func:`default_action_bounds` of ``cfg.stress``; ValueError unless
        ``0 < stress_low < stress_high`` (finite) hold ``cfg.stress``."""
        stress_low, stress_high = self._bounds_given
        lo, hi = default_action_bounds(cfg.stress)
        need = "need finite numbers 0 < stress_low < stress_high"
        if stress_low is not None:
            lo = real_value("stress_low", stress_low, need)
        if stress_high is not None:
            hi = real_value("stress_high", stress_high, need)
        if not 0 < lo < hi:
            raise ValueError(
                f"stress_low={stress_low!r}, stress_high={stress_high!r} are invalid: {need}")
        if not lo <= cfg.stress <= hi:
            raise ValueError(
                f"stress={cfg.stress!r} (the initial target) lies outside the action "
                f"range [stress_low={lo}, stress_high={hi}]")
        return lo, hi

    def _edge_max_gap(self, cfg) -> float:
        """The graph's reduced-gap cut-off: the constructor's ``edge_max_gap``, else
        ``cfg.lub_max_gap``; ValueError unless a finite number > 0."""
        given = self._edge_max_gap_given
        if given is None:
            return float(cfg.lub_max_gap)
        return real_value("edge_max_gap", given, "must be None (the lubrication range "
                          "lub_max_gap) or a finite number > 0", above=0.0)

    # ------------------------------------------------------------------ spaces
    def _make_observation_space(self) -> spaces.Graph:
        cfg = self.config
        a_max = max(1.0, cfg.size_ratio)
        a_min = min(1.0, cfg.size_ratio)
        r_max = 2.0 * a_max * (1.0 + self.edge_max_gap / 2.0) * 1.001
        if self.node_features == "radius":
            nlo, nhi = [a_min], [a_max]
        else:
            nlo, nhi = [a_min, 0.0], [a_max, float(cfg.n_particles - 1)]
        node_space = spaces.Box(low=np.array(nlo, np.float32), high=np.array(nhi, np.float32),
                                dtype=np.float32)
        elo = [0.0, -r_max, -r_max, -1.0, -1.0]
        ehi = [r_max, r_max, r_max, 1.0, 1.0]
        if self.edge_features == "paper+gap":
            elo.append(-2.0 * a_max)
            ehi.append(r_max)
        elif self.edge_features == "paper+xi":
            elo.append(-2.0)
            ehi.append(self.edge_max_gap)
        edge_space = spaces.Box(low=np.array(elo, np.float32), high=np.array(ehi, np.float32),
                                dtype=np.float32)
        return spaces.Graph(node_space=node_space, edge_space=edge_space)

    # ------------------------------------------------------------------ core API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._np_random is None and self._default_seed is not None:
            seed = int(self._default_seed)
        super().reset(seed=seed)
        options = checked_options(options)
        # draw the packing seed from np_random in every case, so the RNG stream does not
        # depend on the options
        packing_seed = int(self.np_random.integers(0, 2**31 - 1))
        if "packing_seed" in options:
            packing_seed = int(options["packing_seed"])
        cfg = self.config.replace(seed=packing_seed)
        adopted = None
        if "checkpoint" in options:
            sim = load_checkpoint(options["checkpoint"], self.config,
                                  options.get("adopt_config", False))
            adopted = sim.config if options.get("adopt_config", False) else None
        elif "state" in options:
            sim = from_state(cfg, options["state"])
        else:
            sim = Simulator(cfg)
        bounds = None if adopted is None else self._action_bounds(adopted)
        if "stress" in options:
            self._check_stress(options["stress"], "reset option stress", bounds)
            sim.target_stress = options["stress"]
        elif "checkpoint" in options:
            self._check_stress(sim.target_stress, f"checkpoint {options['checkpoint']!r}: its "
                               "target stress", bounds)
        if adopted is not None:
            self._adopt(adopted, bounds)
        self.sim = sim
        self.packing_seed = packing_seed
        self._last = {"steps": 0, "wall_time": 0.0, "jammed": False}
        self._ended = None
        obs, info = self._observe()
        return obs, info

    def step(self, action):
        if self.sim is None:
            raise RuntimeError("ShearSuspensionEnv.step called before reset")
        if self._ended is not None:
            raise gym.error.ResetNeeded(
                f"ShearSuspensionEnv.step called after the episode ended ({self._ended}); "
                "call reset() to start a new episode")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,):
            raise ValueError(f"action must have shape (1,) (the target stress), got {np.shape(action)}")
        stress = float(a[0])
        self._check_stress(stress, "action")
        self.sim.target_stress = stress
        res = self.sim.advance(strain=self.strain_per_step)
        # the simulator keeps a per-step rheology series; drop it so long episodes do not
        # grow memory (the step's summary is in info)
        series = self.sim.rheology(clear=True)
        if len(series["Z"]):
            res["step_Z"], res["step_Z_mu"] = float(series["Z"][-1]), float(series["Z_mu"][-1])
        self._last = res
        obs, info = self._observe()
        reward = float(self._reward_fn(self, a.astype(np.float32), info))
        terminated = bool(self.terminate_on_jam and info["jammed"])
        truncated = bool(self.max_strain is not None
                         and info["strain"] >= self.max_strain - 1e-12 and not terminated)
        if terminated:
            self._ended = f"terminated: shear-jammed at strain {info['strain']:.6g}"
        elif truncated:
            self._ended = (f"truncated: max_strain={self.max_strain} reached at strain "
                           f"{info['strain']:.6g}")
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        if self.sim is None:
            raise RuntimeError("ShearSuspensionEnv.render called before reset")
        from fcn_env.render import render_rgb

        st = self.sim.state
        o = self._sim_obs
        return render_rgb(st.positions, st.radii, st.box, st.shift, o.contact_pairs,
                          np.asarray(o.contact_states) >= 2, node_labels=o.node_labels,
                          predicted=self.predicted_labels, size=self.render_size)

    def close(self):
        self.sim = None

    # ------------------------------------------------------------------ helpers
    def _check_stress(self, s, what, bounds=None):
        """ValueError unless the stress ``s`` lies in ``bounds`` (default: the action space)."""
        if bounds is None:
            bounds = float(self.action_space.low[0]), float(self.action_space.high[0])
        lo, hi = bounds
        tol = 1e-6 * hi
        if not (math.isfinite(s) and lo - tol <= s <= hi + tol):
            raise ValueError(f"{what}={s!r} is outside the action space [stress_low={lo}, "
                             f"stress_high={hi}] (use gymnasium.wrappers.ClipAction to clip)")

    def _adopt(self, cfg, bounds):
        """Take ``cfg`` (a loaded checkpoint's) as the env's config; rebuild the spaces."""
        self.config = cfg
        self.edge_max_gap = self._edge_max_gap(cfg)
        self.graph_spec = GraphSpec(self.node_features, self.edge_features, self.edge_max_gap,
                                    self.obs_noise)
        lo, hi = bounds
        self.action_space = spaces.Box(low=np.float32(lo), high=np.float32(hi), shape=(1,),
                                       dtype=np.float32)
        self.observation_space = self._make_observation_space()

    def _observe(self):
        st = self.sim.state
        o = self.sim.observe()
        self._sim_obs = o
        pos = self.graph_spec.observed(st.positions, st.box, st.shift, self.np_random)
        g = self.graph_spec.build(pos, st.radii, st.box, st.shift)
        # noisy inputs may move a contact pair beyond the cutoff: it then has no edge label
        states = edge_contact_states(g.edge_links, o.contact_pairs, o.contact_states,
                                     missing="ignore" if self.obs_noise > 0 else "raise")
        obs = spaces.GraphInstance(nodes=g.nodes, edges=g.edges, edge_links=g.edge_links)
        last = self._last or {}
        jammed = bool(last.get("jammed", False) or getattr(o, "jammed", False))
        info = {
            "strain": float(st.strain),
            "time": float(st.time),
            "shear_rate": float(o.shear_rate),
            "stress": np.array(o.stress, dtype=np.float64),
            "target_stress": float(self.sim.target_stress),
            # a jammed sample has no steady viscosity (its last sigma / rate is ~ +-inf)
            "eta_r": float("nan") if jammed else float(o.eta_r),
            "Z": float(o.Z),
            "Z_mu": float(o.Z_mu),
            "node_labels": np.array(o.node_labels, dtype=np.int8),
            "edge_labels": edge_labels(states),
            "contact_state": states,
            "contact_pairs": np.array(o.contact_pairs, dtype=np.int64),
            "contact_states": np.array(o.contact_states, dtype=np.int8),
            "normal_forces": np.array(o.normal_forces, dtype=np.float64),
            "tangential_forces": np.array(o.tangential_forces, dtype=np.float64),
            "substeps": int(last.get("steps", 0)),
            "jammed": jammed,
            # the arrest monitor (fcn_env.arrest): "flowing", "candidate" (a slow window being
            # confirmed: the episode goes on) or "arrested"; slow episodes that resumed this step
            "arrest_state": self.sim.arrest.state,
            "n_resumed_episodes": int(last.get("arrest", {}).get("n_resumed_episodes", 0)),
        }
        info["step_Z"] = float(last.get("step_Z", info["Z"]))
        info["step_Z_mu"] = float(last.get("step_Z_mu", info["Z_mu"]))
        self.last_wall_time = float(last.get("wall_time", 0.0))
        if self.ragged_info == "list":
            for k in _RAGGED_KEYS:
                info[k] = info[k].tolist()
        if self.wall_time_info:
            info["wall_time"] = self.last_wall_time
        self._obs = obs
        return obs, info

    @property
    def graph(self) -> GraphObs | None:
        """The last observation as a :class:`fcn_env.graph.GraphObs`."""
        return None if self._obs is None else GraphObs(*self._obs)
