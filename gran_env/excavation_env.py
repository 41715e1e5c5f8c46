"""The gran-env environment: a bucket digs granular soil for a task (dump, trench, level), seen as an HR heightmap."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

import sim
from gran_env.config import ExcavationConfig
from gran_env.render import render_site
from gran_env.site import Layout, Workspace, build_site
from gran_env.tasks import TASKS, MapGrid, Task
from sim import rng_state

#: Length of the bucket observation vector (``observe_force`` adds :data:`FORCE_OBS`).
BUCKET_OBS = 11

#: Entries ``observe_force`` adds to the bucket vector: the force (3) and torque (3) on the bucket.
FORCE_OBS = 6

#: The force on the bucket is observed over this many nominal loads' weight, the torque over that
#: times the bucket's length (then clipped to [-1, 1]).
FORCE_SCALE_LOADS = 10.0

#: The keys of ``info["timings_ms"]`` (with ``report_timings``): the simulator's phases
#: (:data:`sim.PHASES`, summed over the step's frames), ``task`` (measuring the masses and the
#: reward), ``observation`` (heightmap and bucket vector) and ``step`` (the whole call) [ms].
STEP_PHASES = (*sim.PHASES, "task", "observation", "step")

#: The option keys :meth:`ExcavationEnv.reset` accepts (none: every reset draws a new site from the seed).
RESET_OPTIONS: tuple[str, ...] = ()

#: The config fields that shape the simulator (its site, particle and grain counts, time
#: stepping): :meth:`ExcavationEnv.get_state` records them and :meth:`ExcavationEnv.set_state`
#: accepts only a state whose values equal the env's own.
STATE_CONFIG_FIELDS = ("task", "soil", "scale", "hr_per_lr", "adaptive", "frame_dt", "substeps", "sleep_speed",
                       "shock_propagation")


class ExcavationEnv(gym.Env, EzPickle):
    """Excavate soil from a bin with a bucket for a task, on a granular PBD simulator.

    ## Description
    A bed of granular soil (position-based-dynamics sand with Coulomb friction and, in cohesive
    soils, cohesion; ``sim``) lies in a bin. Beyond a divider wall is a dump zone. The agent
    moves a kinematic excavator bucket (an open box). The task (``config.task``,
    :mod:`gran_env.tasks`): ``dump`` (``GranEnv/Excavate``): fill the bucket, lift it over the
    divider and tip the soil into the zone; ``trench`` (``GranEnv/Trench-v0``): dig a trench to
    a drawn width, depth and length and put the spoil over the divider; ``level``
    (``GranEnv/Level-v0``, spatial actions): grade mounds and hollows to a drawn plane. The bed
    (the task's terrain) and the soil (``config.soil``: friction, cohesion, density) are drawn
    from the seed at every reset. Below, the dump task; the others in docs/tasks.md.

    ## Action Space
    ``Box(-1, 1, (3,), float32)`` (``action_mode="planar"``) or ``(4,)`` (``"spatial"``):

    | Num | planar | spatial | scaled to |
    |---|---|---|---|
    | 0 | vx | vx | ``max_speed`` m/s (0.6) |
    | 1 | vz | vy | ``max_speed`` m/s |
    | 2 | pitch rate | vz | ``max_pitch_rate`` rad/s (1.2); planar: pitch rate |
    | 3 | - | pitch rate | ``max_pitch_rate`` rad/s |

    Out-of-range actions are clipped to [-1, 1]. The bucket stays inside a workspace: a motion that
    would leave it is reduced (axes dropped in turn) or stopped. The plates keep one particle
    diameter plus 5 mm from every fixed collider. Positive pitch curls the
    bucket (opening up), negative tips it.

    ## Observation Space
    ``Dict`` with
    - ``"heightmap"``: the site's surface from the HR grains, ``Box(0, 255, (1, H, W), uint8)``
      over heights [0, ``max_height``] (H = W = ``heightmap_size``, 64), first image axis along
      y, second along x; grains in the bucket's load and airborne grains are left out. With
      ``heightmap_format="float32"``: ``Box(0, max_height, (H * W,), float32)`` in metres.
      With ``observe_target=True`` (every id but ``Excavate-v0``) a second channel holds the
      task's target height field on the same cells and scale: ``(2, H, W)`` or ``(2 * H * W,)``.
    - ``"bucket"``: ``Box(-1, 1, (11,), float32)``:

    | Num | meaning | scaled from |
    |---|---|---|
    | 0-2 | bucket origin x, y, z | workspace box to [-1, 1] |
    | 3 | pitch | / 1.3 rad |
    | 4-6 | velocity x, y, z | / max_speed |
    | 7 | pitch rate | / max_pitch_rate |
    | 8 | load: mass in bucket / nominal load | clipped to [0, 1] |
    | 9 | task progress (dump: dumped mass / target) | clipped to [0, 1] |
    | 10 | time left in the episode | 1 at reset, 0 at ``episode_steps`` (the ``TimeLimit``) |

    ## Rewards
    With T the target mass (``target_loads`` nominal bucket loads):
    ``r = dump_weight * d(dumped) / T + carry_weight * d(in_bucket) / T
    - spill_weight * d(spilled) / T - effort_weight * mean(a^2) + success_bonus * [target reached]
    + progress_weight * d(load * progress) / T`` (the last a potential-based shaping; 0 turns it
    off). Trench and level tasks: ``error_weight`` times the decrease of the task's error (1 at
    reset, 0 when done) plus their own terms (:mod:`gran_env.rewards`).
    ``info["reward_terms"]`` holds every term; they sum to the reward; ``info["is_success"]`` is
    the task's success.

    ## Starting State
    A close-packed bed cut at a random surface and settled under gravity (at rest), and the
    bucket above the bin's near end, level.

    ## Episode End
    ### Termination
    The dumped mass reaches the target, or the simulation diverges (``info["diverged"]``).
    ### Truncation
    By ``TimeLimit`` after ``max_episode_steps`` (300 at registration). ``gym.make`` applies
    :class:`FollowTimeLimit` above it, which sets ``episode_steps`` (where the time left reaches
    0) to that limit; an env built directly counts down over its ``episode_steps`` argument.

    ## Arguments
    ``gymnasium.make("GranEnv/Excavate-v0", config={...}, preset="fast", render_mode=None)``;
    keyword arguments that are config fields are accepted as well. See
    :class:`gran_env.config.ExcavationConfig` for every field. ``episode_steps`` (direct
    construction; ``gym.make`` sets it from ``max_episode_steps``) is the episode length that
    the time-left observation counts down over.

    ## Version History
    - v1 (``Excavate``): the heightmap's second channel, the target height field.
    - v0: first version; ``Trench-v0`` and ``Level-v0`` start at v0 with the target channel.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: ExcavationConfig | dict | None = None, preset: str | None = None,
                 render_mode: str | None = None, task: Task | None = None, episode_steps: int = 300,
                 **kwargs: Any) -> None:  # fmt: skip
        EzPickle.__init__(self, config=config, preset=preset, render_mode=render_mode, task=task,
                          episode_steps=episode_steps, **kwargs)  # fmt: skip
        if isinstance(task, str):  # a task name: the config's ``task`` field
            kwargs["task"], task = task, None
        if isinstance(config, ExcavationConfig):
            cfg = dataclasses.replace(config, **kwargs) if kwargs else config
        elif config is None or isinstance(config, dict):
            cfg = ExcavationConfig.from_dict({**(config or {}), **kwargs}, preset=preset)
        else:
            raise TypeError(f"config must be an ExcavationConfig, a dict or None, got {type(config).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        if not isinstance(episode_steps, int) or episode_steps < 1:
            raise ValueError(f"episode_steps must be a positive int, got {episode_steps!r}")
        self.config = cfg
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / (cfg.frames_per_step * cfg.frame_dt))}
        if task is not None and not isinstance(task, Task):
            raise TypeError(f"task must be a gran_env.tasks.Task or None, got {type(task).__name__}")
        if task is not None and task.name in TASKS and task.name != cfg.task:
            cfg = dataclasses.replace(cfg, task=task.name)  # the config names the task the env runs
        self.task = task if task is not None else TASKS[cfg.task]()
        self.episode_steps = episode_steps
        self.layout = Layout.for_scale(cfg.scale)
        # plates keep one base diameter (plus 5 mm) from the floor, walls and divider, so no base
        # particle can be squeezed between the bucket and a fixed collider (episodes keep the default
        # radius); in adaptive mode the particles near the bucket are boundary ones and split
        self.workspace = Workspace(self.layout, clearance=2.0 * sim.SimParams().radius + 0.005)
        self._start_x = self.workspace.clearance + self.layout.bucket[3] + 0.02
        self._n_lr = round(sim.scenes.FULL_COUNTS["excavator"] * cfg.scale)
        n = cfg.heightmap_size
        self.grid = MapGrid((0.0, 0.0, self.layout.domain_hi[0], self.layout.width), (n, n))
        channels = 2 if cfg.observe_target else 1
        if cfg.heightmap_format == "uint8":
            hm_space = spaces.Box(0, 255, (channels, n, n), np.uint8)
        else:
            hm_space = spaces.Box(0.0, self.layout.max_height, (channels * n * n,), np.float32)
        self.observation_space = spaces.Dict(
            {"heightmap": hm_space,
             "bucket": spaces.Box(-1.0, 1.0, (BUCKET_OBS + (FORCE_OBS if cfg.observe_force else 0),), np.float32)}
        )
        self._spatial = cfg.action_mode == "spatial"
        self.action_space = spaces.Box(-1.0, 1.0, (4 if self._spatial else 3,), np.float32)
        self.sim: sim.Simulator | None = None
        self._wrench = np.zeros(6)  # the last step's mean force [N] and torque [N m] on the bucket
        self._measured: dict | None = None
        self._steps = 0
        self._window = None
        self._last_obs = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Draw a new site from ``self.np_random`` and return ``(obs, info)``.

        Raises:
            ValueError: ``options`` is not ``None`` or a dict, or has a key that is not one of
                :data:`RESET_OPTIONS` (there are none; the message lists them).
        """
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(f"reset(): options must be a dict or None, got {type(options).__name__}")
            unknown = sorted(set(options) - set(RESET_OPTIONS), key=repr)
            if unknown:
                accepted = ", ".join(RESET_OPTIONS) if RESET_OPTIONS else "none"
                raise ValueError(f"reset(): unknown option key(s) {unknown}; accepted option keys: {accepted}")
        self._apply_num_threads()
        super().reset(seed=seed)
        cfg = self.config
        rng = self.np_random
        ranges = cfg.soil_ranges()
        mu = float(rng.uniform(*ranges["friction_range"]))
        density = float(rng.uniform(*ranges["density_range"]))
        cohesive = ranges["cohesion_range"][1] > 0.0  # a cohesionless soil draws no cohesion
        cohesion = float(rng.uniform(*ranges["cohesion_range"])) if cohesive else 0.0
        params = cfg.sim_params(mu, density, cohesion)
        site_rng = np.random.default_rng(rng.integers(2**63))
        surface = self.task.draw_surface(self.layout, site_rng, cfg)
        self.sim = build_site(self.layout, params, site_rng, surface, cfg.hr_per_lr, self._n_lr, self._start_x)
        self.sim.grains_every_frame = cfg.grain_update == "frame"
        b = self.sim.bucket
        assert self.workspace.allows(b.position, b.pitch), "the start pose must lie in the workspace"
        heights = self.site_heights()
        self.task.reset(self.sim, self.layout, cfg, self.grid, heights)
        self._measured = self.task.measure(self.sim, heights)
        self._steps = 0
        self._diverged = False
        self._wrench[:] = 0.0
        obs = self._get_obs(heights)
        info = self._get_info({})
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        """Advance ``control_dt`` with the bucket moving as ``action`` says."""
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        clock = _StepClock(self.config.report_timings)
        self._apply_num_threads()
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        if self._diverged:
            gym.logger.warn("step() called after the simulation diverged; call reset()")
        a = np.clip(a, -1.0, 1.0)
        cfg = self.config
        if self._spatial:
            vel = np.array([a[0], a[1], a[2]]) * cfg.max_speed
            rate = a[3] * cfg.max_pitch_rate
        else:
            vel = np.array([a[0], 0.0, a[1]]) * cfg.max_speed
            rate = a[2] * cfg.max_pitch_rate
        before = self._measured
        b = self.sim.bucket
        diverged = False
        self._wrench[:] = 0.0
        try:
            for _ in range(cfg.frames_per_step):
                v, r = self.workspace.limit(b.position, b.pitch, vel, rate, cfg.frame_dt)
                b.set_velocity(v, r)
                self.sim.step(1)
                force, torque = self.sim.bucket_wrench()
                self._wrench[:3] += force / cfg.frames_per_step
                self._wrench[3:] += torque / cfg.frames_per_step
                clock.add_frame(self.sim.timings_ms)
            clock.add_grains(self.sim.advance_grains())  # with the bucket's motion of the last frame
            b.set_velocity(np.zeros(3), 0.0)
        except sim.SimulationError:
            diverged = True
        self._steps += 1
        if diverged:
            self._diverged = True
            obs = self._last_obs
            terms = dict.fromkeys(self.task.reward_terms, 0.0)
            info = self._get_info(terms)
            info["diverged"] = True
            return obs, 0.0, True, False, info
        clock.lap(None)
        heights = self.site_heights()
        clock.lap("observation")
        self._measured = self.task.measure(self.sim, heights)
        reward, terms = self.task.reward(before, self._measured, a)
        terminated = self.task.success(self._measured)
        clock.lap("task")
        obs = self._get_obs(heights)
        clock.lap("observation")
        info = self._get_info(terms)
        if self.config.report_timings:
            info["timings_ms"] = clock.finish()
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), bool(terminated), False, info

    def render(self):
        """``rgb_array``: a (H, W, 3) uint8 picture; ``human``: show it in a window (pygame)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.sim is None:
            raise RuntimeError("call reset() before render()")
        lay = self.layout
        heights = self.sim.heightmap((0.0, 0.0, lay.domain_hi[0], lay.width), (128, 64))
        frame = render_site(self.sim, lay, heights, self._get_info({}))
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def close(self) -> None:
        """Close the window, if any; safe to call more than once."""
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None

    # ------------------------------------------------------------------ state
    @property
    def measurements(self) -> Mapping[str, float]:
        """The task's measurement of the site after the last reset or step (read-only; masses in kg)."""
        if self._measured is None:
            raise RuntimeError("call reset() before reading measurements")
        return MappingProxyType(self._measured)

    @property
    def elapsed_steps(self) -> int:
        """Env steps since the last reset (or those of the state :meth:`set_state` restored)."""
        return self._steps

    def get_state(self) -> dict[str, np.ndarray]:
        """The full episode state as plain numpy arrays (no pickle): simulator, counters, generator.

        ``state["config"]`` records the :data:`STATE_CONFIG_FIELDS` of this env's config as
        ``"name=value"`` strings.
        """
        if self.sim is None:
            raise RuntimeError("call reset() before get_state()")
        state = {f"sim_{k}": np.asarray(v) for k, v in self.sim.snapshot().items()}
        state["config"] = np.array(self._state_config())
        p = self.sim.params
        state["soil"] = np.array([p.friction_static, p.density, p.cohesion])
        state["steps"] = np.array(self._steps, dtype=np.int64)
        state["diverged"] = np.array(self._diverged)
        state["np_random"] = rng_state.encode_text(self.np_random)
        state.update({f"task_{k}": v.copy() for k, v in self.task.episode.items()})
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`get_state` output.

        The state must come from an env whose :data:`STATE_CONFIG_FIELDS` equal this env's (the
        other fields, such as reward weights or the observation format, may differ). Nothing
        changes unless the state is restored.

        Raises:
            ValueError: the state is corrupt, or comes from another configuration (the message
                names the differing fields and both values).
        """
        if not isinstance(state, dict):
            raise ValueError("set_state() expects the dict returned by get_state()")
        for key in ("config", "soil", "steps", "diverged", "np_random"):
            if key not in state:
                raise ValueError(f"set_state(): missing {key!r}")
        self._check_state_config(state["config"])
        soil = np.asarray(state["soil"], dtype=np.float64)
        if soil.shape != (3,) or not np.all(np.isfinite(soil)):
            raise ValueError("set_state(): 'soil' must be (friction, density, cohesion)")
        cfg = self.config
        try:
            params = cfg.sim_params(float(soil[0]), float(soil[1]), float(soil[2]))
        except (TypeError, ValueError) as err:
            raise ValueError(f"set_state(): bad soil parameters: {err}") from err
        snap = {k[4:]: v for k, v in state.items() if k.startswith("sim_")}
        n = int(np.asarray(snap.get("lr_n", -1)))
        if n < 1:
            raise ValueError("set_state(): missing or empty particle state")
        rng = np.random.default_rng(0)
        level = self.layout.bed_depth
        site = build_site(self.layout, params, rng, lambda x, y: np.full(np.shape(x), level), cfg.hr_per_lr,
                          self._n_lr, self._start_x)  # fmt: skip
        # rebuild a simulator of the snapshot's size, then restore the snapshot into it
        target = sim.Simulator(params, domain_lo=site.domain_lo, domain_hi=site.domain_hi,
                               capacity=max(2 * n, n + 1), obstacles=site.obstacles, bucket=site.bucket,
                               max_radius=site.max_radius)  # fmt: skip
        hr_x = np.asarray(snap.get("hr_x", np.zeros((0, 3))))
        per_lr = max(1, hr_x.shape[0] // max(n, 1)) if hr_x.ndim == 2 else 1
        target.add_particles(np.asarray(snap["lr_x"], dtype=np.float64)[:n] if np.ndim(snap["lr_x"]) == 2 else
                             np.zeros((n, 3)))  # fmt: skip
        target.hr = sim.upsample.HRParticles(target, per_lr, rng)
        episode = {k[5:]: v for k, v in state.items() if k.startswith("task_")}
        try:
            target.restore(snap)
            self.task.restore(target, self.layout, cfg, self.grid, episode)
            rng_state.decode_text_into(self.np_random, state["np_random"])
        except (ValueError, KeyError, IndexError, TypeError) as err:
            raise ValueError(f"set_state(): the state does not fit this env: {err}") from err
        self.sim = target
        self._measured = self.task.measure(self.sim, self.site_heights())
        self._steps = int(np.asarray(state["steps"]))
        self._diverged = bool(np.asarray(state["diverged"]))
        self._last_obs = None

    def set_episode_steps(self, episode_steps: int) -> None:
        """Count the time-left observation down over ``episode_steps`` steps from the next observation on.

        Raises:
            ValueError: ``episode_steps`` is not a positive int.
        """
        if isinstance(episode_steps, bool) or not isinstance(episode_steps, int) or episode_steps < 1:
            raise ValueError(f"episode_steps must be a positive int, got {episode_steps!r}")
        self.episode_steps = episode_steps
        self._ezpickle_kwargs["episode_steps"] = episode_steps  # a pickled copy keeps it

    # ------------------------------------------------------------------ helpers
    def _state_config(self) -> list[str]:
        # each value in its field's type, so that scale=1 and scale=1.0 record alike
        fields = {f.name: f for f in dataclasses.fields(self.config)}
        return [f"{name}={type(fields[name].default)(getattr(self.config, name))!r}" for name in STATE_CONFIG_FIELDS]

    def _check_state_config(self, recorded) -> None:
        words = np.asarray(recorded)
        if words.ndim != 1 or words.dtype.kind != "U" or not all("=" in w for w in words.tolist()):
            raise ValueError("set_state(): 'config' must be the 'name=value' strings of get_state()")
        theirs = dict(w.split("=", 1) for w in words.tolist())
        ours = dict(w.split("=", 1) for w in self._state_config())
        diff = [f"{k}={theirs.get(k, '<missing>')} in the state, {v} in this env"
                for k, v in ours.items() if theirs.get(k) != v]  # fmt: skip
        if diff:
            raise ValueError(f"set_state(): the state comes from another configuration: {'; '.join(diff)}")

    def _apply_num_threads(self) -> None:
        """Set numba's thread count to ``config.num_threads`` (if nonzero) in the calling thread.

        Called by :meth:`reset` and :meth:`step`, never by the constructor: setting the count
        starts numba's thread pool, and a GNU OpenMP pool started in a parent process makes
        every forked child that runs a parallel kernel abort. A vector env builds one env in the
        parent only to read its spaces, so the pool starts in the worker that steps the env.
        The count is per thread in numba, so it is applied in whichever thread steps.
        """
        n = self.config.num_threads
        if n:
            numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))

    def site_heights(self) -> np.ndarray:
        """The site's heightmap now on :attr:`grid` (the observation's cells), (nx, ny) [m], axis 0 along x.

        Raises:
            sim.SimulationError: the heightmap is not finite.
        """
        if self.sim is None:
            raise RuntimeError("call reset() before site_heights()")
        h = self.sim.heightmap(self.grid.bounds, self.grid.shape)
        if not np.all(np.isfinite(h)):
            raise sim.SimulationError("non-finite heightmap")
        return h

    def _get_obs(self, heights: np.ndarray) -> dict[str, np.ndarray]:
        cfg, lay, s = self.config, self.layout, self.sim
        maps = (heights, self.task.target_heights) if cfg.observe_target else (heights,)
        if cfg.heightmap_format == "uint8":
            img = np.stack([np.clip(h.T / lay.max_height * 255.0, 0, 255).astype(np.uint8) for h in maps])
        else:
            img = np.concatenate([np.clip(h.T, 0.0, lay.max_height).astype(np.float32).ravel() for h in maps])
        b = s.bucket
        ws = self.workspace
        pos = 2.0 * (b.position - ws.lo) / (np.array([ws.hi[0], ws.hi[1], ws.z_max]) - ws.lo) - 1.0
        m = self._measured
        vec = np.concatenate([
            pos,
            [b.pitch / ws.pitch_limit],
            b.velocity / cfg.max_speed,
            [b.pitch_rate / cfg.max_pitch_rate],
            [m["mass_in_bucket"] / self.task.nominal_load, self.task.progress(m),
             1.0 - self._steps / self.episode_steps],
        ])  # fmt: skip
        if cfg.observe_force:
            weight = FORCE_SCALE_LOADS * self.task.nominal_load * s.params.gravity
            vec = np.concatenate([vec, self._wrench[:3] / weight, self._wrench[3:] / (weight * lay.bucket[0])])
        obs = {"heightmap": img, "bucket": np.clip(vec, -1.0, 1.0).astype(np.float32)}
        self._last_obs = obs
        return obs

    def _get_info(self, terms: dict) -> dict:
        s = self.sim
        info = dict(self._measured)
        st = s.stats()
        success = self.task.success(self._measured)
        info.update(
            success=success,
            is_success=success,
            bucket_force=self._wrench[:3].copy(),
            bucket_torque=self._wrench[3:].copy(),
            n_lr=st["n_lr"],
            n_hr=st["n_hr"],
            reward_terms=dict(terms),
            diverged=self._diverged,
        )
        return info

    def _show(self, frame: np.ndarray) -> None:
        try:
            import pygame
        except ImportError as err:
            raise gym.error.DependencyNotInstalled(
                'render_mode="human" needs pygame: pip install "gran-env[human]"'
            ) from err
        if self._window is None:
            pygame.init()
            pygame.display.init()
            self._window = pygame.display.set_mode(frame.shape[1::-1])
        surf = pygame.surfarray.make_surface(frame.transpose(1, 0, 2))
        self._window.blit(surf, (0, 0))
        pygame.event.pump()
        pygame.display.flip()


class FollowTimeLimit(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Make the time-left observation of :class:`ExcavationEnv` follow the ``TimeLimit`` below it.

    ``GranEnv/Excavate-v0`` is registered with this wrapper as an additional wrapper, so
    ``gym.make`` (and ``gym.make_vec``, stable-baselines3's ``make_vec_env``) puts it above the
    ``TimeLimit`` it applies. At construction it reads that limit from ``env.spec.max_episode_steps``
    (``gym.make``'s ``max_episode_steps`` argument, else the registered 300) and passes it to
    :meth:`ExcavationEnv.set_episode_steps`; without a time limit (``max_episode_steps=-1``) the
    env keeps its ``episode_steps``. A ``TimeLimit`` wrapped around the result later is not seen.
    Everything else passes through unchanged.

    Raises:
        ValueError: the unwrapped env is not an :class:`ExcavationEnv`.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if not isinstance(base, ExcavationEnv):
            raise ValueError(f"FollowTimeLimit wraps an ExcavationEnv, got {type(base).__name__}")
        limit = env.spec.max_episode_steps if env.spec is not None else None
        if limit is not None:
            base.set_episode_steps(limit)


class _StepClock:
    """Wall time of one env step per phase (:data:`STEP_PHASES`) [ms]; does nothing when off."""

    def __init__(self, on: bool) -> None:
        self.on = on
        if on:
            self.ms = dict.fromkeys(STEP_PHASES, 0.0)
            self.start = self.last = time.perf_counter()

    def add_frame(self, frame_ms: Mapping[str, float]) -> None:
        """Add the phase times of a simulator frame (``Simulator.timings_ms``)."""
        if self.on:
            for name in sim.PHASES:
                self.ms[name] += frame_ms[name]

    def add_grains(self, ms: float) -> None:
        """Add the time of a grain update outside the frames (:meth:`sim.Simulator.advance_grains`) [ms]."""
        if self.on:
            self.ms["hr_update"] += ms
            self.ms["total"] += ms

    def lap(self, name: str | None) -> None:
        """Charge the time since the last lap to phase ``name`` (``None``: to no phase)."""
        if self.on:
            now = time.perf_counter()
            if name is not None:
                self.ms[name] += (now - self.last) * 1e3
            self.last = now

    def finish(self) -> dict[str, float]:
        """The phase times of the step, ``step`` being the whole call so far."""
        self.ms["step"] = (time.perf_counter() - self.start) * 1e3
        return dict(self.ms)

