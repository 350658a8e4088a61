"""``hetmarl calibrate``: fit a scenario's friction, acceleration and control delay to a robot's log.

The paper tuned give_way's robots to the real RoboMasters (appendix C): linear friction with drag
held at 0, the maximum acceleration, and the control delay. This module does the same fit to a
logged trajectory of one robot (``calibration.log``), replaying its commands through the scenario's
own simulator (``calibration.replay``) and choosing the parameters whose velocities match the
measured ones best (least squares).

The residual is the measured velocity against the simulated one: the parameters act on the
velocity, and a velocity error does not accumulate the way a position error does (the position
residual is reported as a check).

The method is a batched bracketing search, not a gradient fit. The delay is a whole number of
steps, which no gradient reaches; the force limit acts only while it clamps, so the residual is
flat in ``a_range`` wherever it does not (a gradient there is zero, and a fit stalls or wanders);
and VMAS's cost on a CPU is its per-step Python overhead: a replay of a thousand candidates in
one batch costs about 1.4 times a replay of one (2-core machine), less than one forward and
backward pass of a single candidate. Round 1 covers every delay up to ``max_delay`` on a coarse grid (``a_range``
spaced geometrically, friction linearly); each later round brackets the best point one grid step
either side, at the best delay and its two neighbours, with a finer grid (moving, not shrinking,
when the best point sits on the edge). A quadratic fitted to the last round's residuals gives the
estimate between grid points and, from its curvature, a standard error (least squares with white
measurement noise). When the force never reached its limit in the log, the residual does not
rise for larger ``a_range``: the fit says so and reports a lower bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hetmarl.calibration.log import RobotLog, read_log
from hetmarl.calibration.replay import ACCEL, DELAY, DRAG, FRICTION, Baseline, Candidates, Replay
from hetmarl.config_text import parse_overrides
from hetmarl.envs import check_scenario
from hetmarl.errors import HetmarlError
from hetmarl.presets import resolve_config
from hetmarl.threads import torch_threads

# Round 1's grid; a later round may move past it up to the hard limits.
A_GRID = (0.1, 10.0, 9)  # geometric: from, to, points
MU_GRID = (0.0, 1.0, 9)  # linear
A_LIMITS, MU_LIMITS = (0.01, 100.0), (0.0, 10.0)
FINE_POINTS = 9  # per parameter in each later round
ROUNDS = 3  # rounds that shrink the bracket, the first included (moving rounds come on top, at most MAX_MOVES)
MAX_MOVES = 4
UNLIMITED = 1e4  # an a_range the force never reaches: to see whether the limit acted at all


@dataclass
class Calibration:
    """A fit, with everything ``hetmarl calibrate`` prints."""

    baseline: Baseline
    source: str
    steps: int
    a_range: float
    a_range_se: float | None
    """Standard error; None when the log does not determine it (see ``a_range_lower``)."""
    a_range_lower: float | None
    """Set when the force never reached its limit: every a_range above this fits as well."""
    friction: float
    friction_se: float | None
    delay: int
    vel_rms: float
    pos_rms: float
    rms_by_delay: dict[int, float]
    clipped: int
    """Commands whose norm exceeds the scenario's speed range (the scenario clips them too)."""
    overrides: list[str] = field(default_factory=list)

    def fitted_kwargs(self) -> dict[str, float | int]:
        """The scenario kwargs to train with."""
        kwargs: dict[str, float | int] = {FRICTION: _round(self.friction)}
        if self.a_range_lower is None:
            kwargs[ACCEL] = _round(self.a_range)
        elif self.baseline.a_range < self.a_range_lower:  # the scenario's own value would be too weak
            kwargs[ACCEL] = _round(self.a_range_lower)
        kwargs[DELAY] = self.delay
        if self.baseline.drag_is_kwarg:
            kwargs[DRAG] = 0.0
        return kwargs

    def set_lines(self) -> list[str]:
        """``--set`` arguments for ``hetmarl train SCENARIO`` (after the ones the fit was made with)."""
        return [*self.overrides, *(f"env.kwargs.{k}={v}" for k, v in self.fitted_kwargs().items())]

    def yaml_block(self) -> str:
        """The same settings as ``set_lines`` as a ``--config`` file."""
        tree: dict = {}
        for key, value in parse_overrides(self.set_lines()).items():
            parts = key.split(".")
            path = parts[:2] + [".".join(parts[2:])] if parts[:2] == ["env", "kwargs"] else parts
            node = tree
            for part in path[:-1]:
                node = node.setdefault(part, {})
            node[path[-1]] = value
        return yaml.safe_dump(tree, sort_keys=False)

    def to_dict(self) -> dict:
        b = self.baseline
        return {
            "scenario": b.scenario,
            "source": self.source,
            "dt": b.dt,
            "steps": self.steps,
            FRICTION: {"value": self.friction, "se": self.friction_se, "scenario": b.friction},
            ACCEL: {"value": self.a_range, "se": self.a_range_se, "lower_bound": self.a_range_lower, "scenario": b.a_range},
            DELAY: {"value": self.delay, "seconds": self.delay * b.dt, "scenario": b.delay, "vel_rms_by_delay": self.rms_by_delay},
            DRAG: {"value": 0.0 if b.drag_is_kwarg else b.drag, "kwarg": b.drag_is_kwarg, "scenario": b.drag},
            "residual": {"vel_rms": self.vel_rms, "pos_rms": self.pos_rms},
            "clipped_commands": self.clipped,
            "set": self.set_lines(),
            "yaml": self.yaml_block(),
        }

    def checked(self) -> Calibration:
        """Confirm that ``hetmarl train`` accepts the printed lines: they build a checked config."""
        cfg = resolve_config(self.baseline.scenario, overrides=self.set_lines())
        check_scenario(cfg.env.scenario, cfg.env.kwargs)
        return self

    def report(self) -> str:
        b = self.baseline
        lines = [f"calibrate {b.scenario} from {self.source}: {self.steps} steps of dt {b.dt:g} s ({self.steps * b.dt:.3g} s)"]
        lines.append(f"  {FRICTION:<16}{_value(self.friction, self.friction_se)}  m/s^2 as a deceleration (scenario: {b.friction:g})")
        if self.a_range_lower is None:
            accel = _value(self.a_range, self.a_range_se)
        else:
            accel = f">= {self.a_range_lower:.4g} (the force never reached its limit in this log; any larger value fits as well)"
        top = f"; top acceleration {_top_accel(self, b):.4g} m/s^2" if self.a_range_lower is None else ""
        lines.append(f"  {ACCEL:<16}{accel}  (scenario: {b.a_range:g}{top})")
        near = ", ".join(f"{d}: {r:.4g}" for d, r in sorted(self.rms_by_delay.items()) if abs(d - self.delay) == 1)
        others = f"; velocity RMS at {near} m/s" if near else ""
        lines.append(f"  {DELAY:<16}{self.delay} steps = {self.delay * b.dt:.3g} s  (scenario: {b.delay}{others})")
        drag = (
            f"held at 0, as in the paper's calibration (scenario: {b.drag:g})"
            if b.drag_is_kwarg
            else f"{b.drag:g}, fixed by {b.scenario} (no drag kwarg)"
        )
        lines.append(f"  {DRAG:<16}{drag}")
        lines.append(f"  fit residual: velocity RMS {self.vel_rms:.4g} m/s, position RMS {self.pos_rms:.4g} m")
        if self.clipped:
            lines.append(
                f"  note: {self.clipped} commands exceed the scenario's speed range {b.u_range:g} and were clipped, as in training"
            )
        lines.append(f"train with:\n  hetmarl train {b.scenario} " + " ".join(f"--set {s}" for s in self.set_lines()))
        lines.append("or in a --config file:\n" + self.yaml_block().rstrip())
        return "\n".join(lines)


def calibrate(
    path: str | Path,
    scenario: str,
    overrides: list[str] | tuple[str, ...] = (),
    cmd_topic: str | None = None,
    odom_topic: str | None = None,
    twist_frame: str = "body",
    cmd_scale: float = 1.0,
    max_delay: int = 10,
) -> Calibration:
    """Read a robot's log (CSV or bag) and fit ``scenario``'s friction, acceleration and delay to it."""
    if not math.isfinite(cmd_scale) or cmd_scale <= 0:
        raise HetmarlError(f"--cmd-scale must be a positive number, got {cmd_scale}")
    # One thread: the replay's tensors are small, and more threads only add contention.
    with torch_threads(1):
        replay = Replay(scenario, overrides)
        log = read_log(path, replay.dt, cmd_topic, odom_topic, twist_frame)
        log = RobotLog(log.t, log.cmd * cmd_scale, log.pos, log.vel, log.source)
        return fit(log, replay, max_delay)


def fit(log: RobotLog, replay: Replay, max_delay: int = 10) -> Calibration:
    """The least-squares fit of friction, ``a_range`` and delay to ``log`` (on ``replay``'s dt grid)."""
    if max_delay < 0:
        raise HetmarlError(f"--max-delay must be 0 or more steps, got {max_delay}")
    largest = float(np.linalg.norm(log.cmd[:-1], axis=-1).max())
    if largest < replay.dead_zone:
        raise HetmarlError(
            f"robot log {log.source!r}: no command reaches {replay.baseline.scenario}'s dead zone of {replay.dead_zone:g} "
            f"(the largest is {largest:.3g}), so the replayed robot never moves; are the commands in m/s (--cmd-scale)?"
        )
    if max_delay > (len(log.t) - 1) // 2:
        raise HetmarlError(f"--max-delay {max_delay} is too long for a log of {len(log.t)} steps (at most {(len(log.t) - 1) // 2})")
    search = _Search(replay, log)
    a_axis = np.geomspace(*A_GRID[:2], A_GRID[2])
    mu_axis = np.linspace(*MU_GRID[:2], MU_GRID[2])
    a_step, mu_step = a_axis[1] / a_axis[0], mu_axis[1] - mu_axis[0]  # geometric, linear
    all_delays = np.arange(max_delay + 1)
    best, a_free = search.round(a_axis, mu_axis, all_delays)
    shrinks = moves = 0
    while shrinks < ROUNDS - 1:
        a, mu, d = best
        if _on_edge(a, mu, a_axis, mu_axis, a_free) and moves < MAX_MOVES:
            moves += 1  # the minimum lies beyond the bracket: move the bracket there, same steps
            a_axis = _clip(a_axis * (a / math.sqrt(a_axis[0] * a_axis[-1])), A_LIMITS, a)
            mu_axis = _clip(mu_axis + (mu - (mu_axis[0] + mu_axis[-1]) / 2), MU_LIMITS, mu)
        else:
            shrinks += 1  # bracket the best point one grid step either side, with a finer grid
            a_axis = _clip(np.geomspace(a / a_step, a * a_step, FINE_POINTS), A_LIMITS, a)
            mu_axis = _clip(np.linspace(mu - mu_step, mu + mu_step, FINE_POINTS), MU_LIMITS, mu)
            a_step, mu_step = a_step ** (2 / (FINE_POINTS - 1)), 2 * mu_step / (FINE_POINTS - 1)
        # Until the first shrink every delay is searched; then the best one and its neighbours.
        delays = all_delays if shrinks == 0 else np.arange(max(d - 1, 0), min(d + 1, max_delay) + 1)
        best, a_free = search.round(a_axis, mu_axis, delays)

    a, mu, d = best
    ssr_min = search.seen[best]
    s2 = ssr_min / max(log.vel[1:].size - 3, 1)  # the measurement noise's variance, from the residual
    # The residual is quadratic only near its minimum: fit it on the points two grid steps around.
    near_a = a_axis[(a_axis >= a / a_step**2 * 0.9999) & (a_axis <= a * a_step**2 * 1.0001)]
    near_mu = mu_axis[np.abs(mu_axis - mu) <= 2 * mu_step * 1.0001]
    # With a free a_range, friction is fitted where the limit never acts (a_range = UNLIMITED).
    a_fit, mu_fit, a_se, mu_se = _quadratic(search.seen, np.array([UNLIMITED]) if a_free else near_a, near_mu, d, s2)
    a_se = a_se if a_se is not None else search.halfwidth(0, d, s2)
    mu_se = mu_se if mu_se is not None else search.halfwidth(1, d, s2)
    a_lower = None
    if a_free:
        # The force never reached its limit: find the weakest limit that still fits as well.
        search.round(np.geomspace(A_LIMITS[0], a, 25), np.array([mu]), np.array([d]))
        a_lower = min(x for (x, y, dd), s in search.seen.items() if dd == d and y == mu and s - ssr_min < s2)
        a_fit, a_se = a_lower, None
    pos, vel = search.best_pos, search.best_vel
    rms_by_delay = {int(k): math.sqrt(v / log.vel[1:].size) for k, v in sorted(search.by_delay().items())}
    return Calibration(
        baseline=replay.baseline,
        source=log.source,
        steps=len(log.t),
        a_range=a_fit,
        a_range_se=a_se,
        a_range_lower=a_lower,
        friction=mu_fit,
        friction_se=mu_se,
        delay=d,
        vel_rms=float(np.sqrt(((vel - log.vel[1:]) ** 2).mean())),
        pos_rms=float(np.sqrt(((pos + log.pos[0] - log.pos[1:]) ** 2).mean())),
        rms_by_delay=rms_by_delay,
        clipped=int((np.linalg.norm(log.cmd[:-1], axis=-1) > replay.u_range * (1 + 1e-6)).sum()),
        overrides=list(replay.overrides),
    ).checked()


class _Search:
    """Every candidate replayed so far, by (a_range, friction, delay), with its residual."""

    def __init__(self, replay: Replay, log: RobotLog):
        self.replay, self.log = replay, log
        self.seen: dict[tuple[float, float, int], float] = {}  # sum of squared velocity errors
        self.best_ssr = math.inf
        self.best_pos = self.best_vel = np.zeros((len(log.t) - 1, 2))

    def round(self, a_axis: np.ndarray, mu_axis: np.ndarray, delays: np.ndarray) -> tuple[tuple[float, float, int], bool]:
        """Replay the whole grid in one batch; the best finite point and whether a_range is free.

        Every round also replays a force limit the robot never reaches (a_range = UNLIMITED): if
        that fits as well as the best (within the noise), the limit never acted in this log.
        """
        a, mu, d = (x.ravel() for x in np.meshgrid(np.append(a_axis, UNLIMITED), mu_axis, delays, indexing="ij"))
        pos, vel = self.replay.run(Candidates(a, mu, d), self.log.cmd[:-1], self.log.vel[0])
        ssr = ((vel - self.log.vel[None, 1:]) ** 2).sum(axis=(1, 2))
        self.seen.update({(float(x), float(y), int(k)): float(s) for x, y, k, s in zip(a, mu, d, ssr)})
        finite = a < UNLIMITED
        i = int(np.flatnonzero(finite)[np.argmin(ssr[finite])])
        if ssr[i] < self.best_ssr:
            self.best_ssr, self.best_pos, self.best_vel = float(ssr[i]), pos[i], vel[i]
        s2 = ssr[i] / max(self.log.vel[1:].size - 3, 1)
        a_free = bool(ssr[~finite].min() - ssr[i] < s2)
        return (float(a[i]), float(mu[i]), int(d[i])), a_free

    def halfwidth(self, index: int, delay: int, s2: float) -> float | None:
        """Half the spread of a parameter over the points whose residual is within s2 of the best:
        the 1-sigma interval of a profile, for a residual that is not quadratic."""
        ssr_min = min(s for k, s in self.seen.items() if k[2] == delay)
        values = [k[index] for k, s in self.seen.items() if k[2] == delay and k[0] < UNLIMITED and s - ssr_min <= s2]
        return (max(values) - min(values)) / 2 if len(set(values)) > 1 else None

    def by_delay(self) -> dict[int, float]:
        """The smallest residual found at each delay."""
        found: dict[int, float] = {}
        for (_, _, d), s in self.seen.items():
            found[d] = min(found.get(d, math.inf), s)
        return found


# The drive of the example log and the tests, as (direction in units of the speed range, seconds):
# starts and reversals at full speed (where the force limit clamps), holds (where friction shows
# against the controller) and stops. A robot driven like this gives a log the fit can use.
DRIVE = (((0, 0), 0.4), ((1, 0), 1.2), ((-1, 0), 1.2), ((0, 0), 0.8), ((0, 1), 1.0), ((0.6, -0.8), 1.0), ((0, 0), 0.6))


def calibration_drive(dt: float, speed: float) -> np.ndarray:
    """``DRIVE`` as commands ``[T, 2]`` (m/s) at ``speed``, one per step of ``dt``."""
    return np.concatenate([np.tile(np.array(d, dtype=float) * speed, (round(s / dt), 1)) for d, s in DRIVE])


def simulate_logs(
    replay: Replay,
    cands: Candidates,
    commands: np.ndarray,
    pos_noise: float = 0.0,
    vel_noise: float = 0.0,
    seed: int = 0,
    start: tuple[float, float] = (0.0, 0.0),
) -> list[RobotLog]:
    """Logs of robots with known parameters: the replay of ``commands`` from rest at ``start``,
    with Gaussian measurement noise (standard deviations in m and m/s) on every state but the first."""
    pos, vel = replay.run(cands, commands, np.zeros(2))
    t = replay.dt * np.arange(len(commands) + 1)
    cmd = np.concatenate([commands, np.zeros((1, 2))])  # the last row's command is never seen
    logs = []
    for k in range(len(cands)):
        rng = np.random.default_rng([seed, k])  # log k's noise does not depend on the others
        p = np.concatenate([np.zeros((1, 2)), pos[k] + rng.normal(0.0, pos_noise, pos[k].shape)]) + np.array(start)
        v = np.concatenate([np.zeros((1, 2)), vel[k] + rng.normal(0.0, vel_noise, vel[k].shape)])
        logs.append(RobotLog(t, cmd.copy(), p, v, source=f"simulated {replay.baseline.scenario} #{k}"))
    return logs


def _on_edge(a: float, mu: float, a_axis: np.ndarray, mu_axis: np.ndarray, a_free: bool) -> bool:
    """Whether the best point lies on an edge of the bracket that is not a hard limit (a free
    a_range has no minimum to move towards)."""
    a_edge = not a_free and a in (a_axis[0], a_axis[-1]) and A_LIMITS[0] < a < A_LIMITS[1]
    mu_edge = (mu == mu_axis[0] and mu > MU_LIMITS[0]) or (mu == mu_axis[-1] and mu < MU_LIMITS[1])
    return bool(a_edge or mu_edge)


def _clip(axis: np.ndarray, limits: tuple[float, float], centre: float) -> np.ndarray:
    """The axis inside the hard limits; the current best point stays on it exactly."""
    inside = axis[(axis >= limits[0]) & (axis <= limits[1])]
    return np.unique(np.append(inside, centre))


def _quadratic(seen, a_axis, mu_axis, d, s2) -> tuple[float, float, float | None, float | None]:
    """The minimum of a quadratic fitted to the last round's residuals at delay ``d``, and its errors.

    For least squares, ``SSR ~ SSR_min + dx' H dx / 2`` with ``H = 2 J'J``, and the parameters'
    covariance is ``s2 (J'J)^-1 = 2 s2 H^-1``. A parameter held fixed (a one-point axis) is left
    out. Falls back to the best grid point, with no errors, where the quadratic has no minimum
    inside the bracket.
    """
    axes = (a_axis, mu_axis)
    pts = [(x, y, s) for (x, y, dd), s in seen.items() if dd == d and all(ax[0] <= v <= ax[-1] for ax, v in zip(axes, (x, y)))]
    p, s = np.array([(x, y) for x, y, _ in pts]), np.array([v for *_, v in pts])
    x0 = p[int(np.argmin(s))]
    free = [i for i, ax in enumerate(axes) if len(ax) > 1]
    scale = np.array([ax[-1] - ax[0] for ax in axes])[free]  # scaled, for a well-posed solve
    u = (p[:, free] - x0[free]) / scale
    pairs = [(i, j) for i in range(len(free)) for j in range(i, len(free))]
    design = np.stack([np.ones(len(s)), *u.T, *(u[:, i] * u[:, j] for i, j in pairs)], axis=-1)
    c = np.linalg.lstsq(design, s, rcond=None)[0]
    hessian = np.zeros((len(free), len(free)))
    for (i, j), q in zip(pairs, c[1 + len(free) :]):
        hessian[i, j] = hessian[j, i] = 2 * q if i == j else q
    fitted = [float(v) for v in x0]
    errors: list[float | None] = [None, None]
    if np.all(np.linalg.eigvalsh(hessian) > 0):
        step = np.linalg.solve(hessian, -c[1 : 1 + len(free)])
        if np.all(np.abs(step) <= 0.5):  # inside the bracket; beyond it the quadratic is not to be trusted
            se = np.sqrt(np.diag(2 * s2 * np.linalg.inv(hessian))) * scale
            for k, i in enumerate(free):
                fitted[i], errors[i] = float(x0[i] + step[k] * scale[k]), float(se[k])
    return fitted[0], max(fitted[1], 0.0), errors[0], errors[1]


def _round(x: float) -> float:
    """Four significant digits: far finer than any fit's error, short enough to read."""
    return float(f"{x:.4g}")


def _value(x: float, se: float | None) -> str:
    return f"{x:.4g} +- {se:.2g}" if se is not None else f"{x:.4g} (no error estimate: the residual has no clear minimum)"


def _top_accel(cal: Calibration, b: Baseline) -> float:
    """The net acceleration at full force while moving: (a_range + friction) / mass - friction."""
    return (cal.a_range + cal.friction) / b.mass - cal.friction
