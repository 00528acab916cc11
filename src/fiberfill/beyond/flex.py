"""Fibers that bend (beyond the paper: ``--flex``, ``--settle``; docs/flex.md).

The paper ends with its next step: taking into account how fibers deform where they touch
would let the method form more kinds of aggregate, such as noodles. After the rigid fit,
``relax`` treats each fiber as a discrete elastic rod: inextensible (its segments keep
their lengths), with an elastic energy measured against its own crimped rest shape (the
bend at each inner vertex and the twist between consecutive bends, ``kernels/flex.py``),
each bend held within ``allowance`` of its rest (``LIMIT_RATIO``, ``_Relaxation.finish``),
held inside by the shape's signed distance grid, pushed apart where it overlaps another
fiber (with ``contacts``) and, with ``settle``, pulled down by gravity so that fibers pile
up and bend over the ones below. The energy is in units where an overlap of one fiber
radius costs 1: ``stiffness`` is what bending a joint by one radian costs.

Under gravity the fibers are by default laid down one at a time (``FlexParams.drop``,
``lay_down.py``): each falls onto the pile of those before it, which holds still, and
bends over it; with contacts and no gravity they are inserted one at a time into the still
pack (``FlexParams.insert``). Otherwise every step is Jacobi (each fiber moves against a
snapshot of the others). Either way the same seed gives the same bytes on any thread count.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from .._util import FiberfillError
from ..aggregate import fiber_offsets, vertex_index
from ..kernels import flex as _fk
from .contact_pass import segment_lengths, snapshot
from .lay_down import insert, lay_down

__all__ = [
    "FlexParams",
    "FlexResult",
    "relax",
    "parse_up",
    "flex_params",
    "deformation",
    "DEFORMATION_KEYS",
    "TWIST_RATIO",
]

log = logging.getLogger(__name__)

#: The bend allowance's barrier: ``LIMIT_RATIO k w max(0, |theta - rest| - allowance)^2`` a
#: joint, ``w`` the fiber's barrier weight, 0 until one of its bends goes beyond the
#: allowance, then doubled (from 1, up to LIMIT_MOST) at each step that looks at every fiber
#: while one stays beyond, and halved while none does, off (0) again after 1, so that a
#: bend that went beyond for a moment does not slow its fiber for good; the fiber's step
#: shortens with it (``_steps``), as with a lasting contact. A stiffer barrier (64) slowed
#: the fibers it held so that a settled pile was left overlapping (5 of 30 noodles dropped
#: against 1 to 3); projecting the bends back in every step too (12). docs/flex.md has more.
LIMIT_RATIO = 2.0
LIMIT_MOST = 16.0
#: Twist stiffness over bending stiffness: ``G J / E I = 1 / (1 + nu)`` for a round rod,
#: 0.77 at a Poisson ratio of 0.3.
TWIST_RATIO = 0.77
#: Contacts aim at this much more clearance than needed, in fiber radii, so that the soft
#: contacts' equilibrium leaves none overlapping.
_EXTRA = 0.05
#: Every this many steps a step looks at every fiber; between, only at those still moving
#: or touching.
REFRESH = 10
#: The most a lasting contact's weight grows to (doubling at each step that looks at every
#: fiber): a soft contact balanced against a bend or the wall leaves some overlap, a stiff
#: one less.
_MOST_WEIGHT = 256.0
#: Inextensible: no segment's length may change by more than this share (issue 23's 0.1 %).
#: The relaxation is not converged before; a fiber still stretched more at the iteration
#: cap is not written bent: it keeps the rigid fit's shape (``flex_reverted``).
STRETCH_LIMIT = 1e-3
#: The most calls of the projections alone (each five rounds, on the fibers still stretched
#: or beyond the allowance) that give squeezed segments their lengths back and bring bends
#: back within the allowance (``_Relaxation.finish``; 200 left 30 settled noodles' bends
#: 0.45 degrees beyond).
FINISH_ROUNDS = 1000
#: Steps after settling with gravity eased to SETTLED_WEIGHT of itself: the pile's full
#: weight presses its fibers into one another; eased, they part and stay where they lie.
SETTLED_STEPS = 300
SETTLED_WEIGHT = 0.1
#: A fiber keeps stepping while a bend is beyond the allowance by more than this (radians),
#: even when it touches nothing (and, without gravity, while it is stretched beyond
#: STRETCH_LIMIT): the relaxation is not converged before.
BEND_SLACK = math.radians(0.1)
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def parse_up(text) -> tuple[float, float, float]:
    """``--settle``'s axis: the up direction (fibers fall down it): ``x``, ``y``, ``z``
    (``-x`` ... for the other way) or a unit vector ``a,b,c`` (within 1e-3)."""
    if isinstance(text, str):
        t = text.strip().lower()
        sign = -1.0 if t.startswith("-") else 1.0
        if t.lstrip("+-") in _AXES:
            return tuple(sign * v for v in _AXES[t.lstrip("+-")])
        try:
            v = np.array([float(p) for p in t.split(",")])
        except ValueError:
            v = np.zeros(0)
    else:
        v = np.asarray(text, float).ravel()
    if v.shape != (3,) or not np.isfinite(v).all() or abs(np.linalg.norm(v) - 1) > 1e-3:
        raise FiberfillError(
            f"settle axis {text!r} is not x, y, z (or -x, -y, -z) or a unit vector a,b,c"
        )
    return tuple(float(c) for c in v / np.linalg.norm(v))


@dataclass(frozen=True)
class FlexParams:
    """Settings of the flexible relaxation.

    Parameters
    ----------
    stiffness : float
        Bending stiffness ``k``: bending a joint by one radian from its rest costs ``k``
        times an overlap of one fiber radius (twist: ``TWIST_RATIO k``). Small: floppy
        (noodles); large: springy.
    up : (3,) float or None
        With gravity (``--settle``): the up direction, fibers fall down it. None: no gravity.
    weight : float
        Gravity's pull on a vertex, in the same units: moving a vertex down by one radius
        gains ``weight`` (with ``stiffness`` 1 a fiber drapes over what it lies on).
    iterations : int
        The most steps.
    momentum : float
        The heavy ball's ``beta`` in [0, 1).
    tolerance : float
        Converged when no two fibers overlap and, under gravity, no vertex moved more than
        this many radii in a step; a fiber that moves less and touches nothing rests until
        the next step that looks at every fiber.
    allowance : float
        Degrees a joint's bend may change from its rest, in [0, 180]: each step keeps every
        bend within ``rest +- allowance`` (within the crimp's theta range widened by it),
        after a barrier ``LIMIT_RATIO k max(0, |theta - rest| - allowance)^2`` in the
        energy. Where the wall and the segments' lengths leave no room the wall wins, then
        the lengths: ``measures["flex_bend_excess_deg"]`` reports what is left over. 180:
        no limit.
    drop : bool
        With gravity: lay the fibers down one at a time (``lay_down.py``), each onto the wall
        and those before it, the pile holding still (the projections keep it clear of the
        pile; ``weight`` pulls it, ``momentum`` carries it); False: every fiber falls and
        relaxes at once, against a snapshot of the others (``iterations`` steps).
    friction : float
        Laid down: the Coulomb friction of a vertex the wall or the pile pushed back (it
        keeps none of its move along the surface within ``friction`` times that push).
    flat : bool
        Laid down: each fiber first turned about its centroid so that its ends lie level
        (moved up, or across towards the middle of the shape's box, until it fits), as
        fibers poured onto a pile land.
    drop_steps : int
        Laid down or inserted: the most steps a fiber takes to come to rest; it joins the
        pile where it is then.
    insert : bool
        With contacts (``--no-overlap``) and no gravity: insert the fibers one at a time
        into the still pack of those before them, each bending out of it where it lies, and
        give those that find no room new poses, up to ``lay_down.ROUNDS`` times
        (``lay_down.insert``); False: every fiber relaxes at once (``iterations`` steps).
    """

    stiffness: float = 1.0
    up: tuple | None = None
    weight: float = 1.0
    iterations: int = 1500
    momentum: float = 0.8
    tolerance: float = 1e-2
    allowance: float = 45.0
    drop: bool = True
    friction: float = 0.05
    flat: bool = True
    drop_steps: int = 300
    insert: bool = True

    def __post_init__(self):
        k = self.stiffness
        if not (isinstance(k, int | float) and not isinstance(k, bool) and math.isfinite(k)
                and k > 0):  # fmt: skip
            raise FiberfillError(f"flex stiffness is {k!r}; it must be a finite number > 0")
        if self.up is not None:
            object.__setattr__(self, "up", parse_up(self.up))
        for key, lo, hi in (("weight", 0.0, 1e3), ("momentum", 0.0, 0.99),
                            ("tolerance", 1e-9, 1.0), ("allowance", 0.0, 180.0),
                            ("friction", 0.0, 10.0)):  # fmt: skip
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise FiberfillError(f"flex {key} is {v!r}; it must be in [{lo:g}, {hi:g}]")
        for key in ("iterations", "drop_steps"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise FiberfillError(f"flex {key} is {v!r}; need a whole number >= 1")

    def as_dict(self) -> dict:
        return {"stiffness": self.stiffness, "up": None if self.up is None else list(self.up),
                "weight": self.weight, "iterations": self.iterations,
                "momentum": self.momentum, "tolerance": self.tolerance,
                "allowance": self.allowance, "drop": self.drop, "friction": self.friction,
                "flat": self.flat, "drop_steps": self.drop_steps,
                "insert": self.insert}  # fmt: skip


@dataclass
class FlexResult:
    """What the relaxation did.

    Attributes
    ----------
    points : (V, 3) float64
    steps : int
    converged : bool
    energy : (F,) float64
        Each fiber's elastic energy at the end.
    bend_change_deg : (F,) float64
        Each fiber's largest change of a joint's bend from its rest, in degrees.
    allowance : float
        The allowance it was held to, in degrees.
    stretch : (F,) float64
        Each fiber's largest relative change of a segment's length.
    depth, protrusion : (F,) float64
        The deepest contact (where contacts counted) and the largest ``sdf + margin``.
    seconds : float
    reverted : int
        Fibers still stretched beyond ``STRETCH_LIMIT`` at the end, put back as they came
        in (shape and place: the rigid fit's; ``relax``).
    dropped : int
        Fibers ``flex_fill.flex_fibers`` removed: those that still stuck out
        (``misfit="drop"``) and, laid down or inserted, those that found no room or were
        reverted.
    reverted_fibers : (F,) bool
        Which fibers were reverted.
    unplaced : (F,) bool
        Laid down or inserted: the fibers that found no room (``lay_down.py``).
    """

    points: np.ndarray
    steps: int
    converged: bool
    energy: np.ndarray
    bend_change_deg: np.ndarray
    stretch: np.ndarray
    depth: np.ndarray
    protrusion: np.ndarray
    seconds: float
    reverted: int = 0
    allowance: float = 180.0
    dropped: int = 0
    reverted_fibers: np.ndarray | None = None
    unplaced: np.ndarray | None = None

    @property
    def bend_excess_deg(self) -> np.ndarray:
        """Each fiber's largest bend change beyond the allowance ``(F,)``, degrees (0 within)."""
        return np.maximum(self.bend_change_deg - self.allowance, 0.0)

    def measures(self) -> dict:
        return {
            "flex_steps": self.steps,
            "flex_converged": self.converged,
            "flex_bend_max_deg": float(self.bend_change_deg.max(initial=0.0)),
            "flex_bend_mean_deg": float(self.bend_change_deg.mean()) if len(self.energy) else 0.0,
            "flex_bend_excess_deg": float(self.bend_excess_deg.max(initial=0.0)),
            "flex_stretch_max": float(self.stretch.max(initial=0.0)),
            "flex_energy_mean": float(self.energy.mean()) if len(self.energy) else 0.0,
            "flex_seconds": self.seconds,
            "flex_reverted": self.reverted,
            "flex_dropped": self.dropped,
        }


def _steps(radii, seg_len, k_bend, k_twist, contact_w=1.0, k_limit=0.0):
    """Each fiber's gradient step: half the inverse of a bound on a vertex's curvature of
    the energy (contacts ``4 c / r^2``, bends, twists and the allowance's barrier
    ``12 (k_b + k_t + k_l) / s^2``)."""
    bends = 12.0 * (k_bend + k_twist + k_limit) / np.maximum(seg_len, 1e-12) ** 2
    return 0.5 / (4.0 * contact_w / radii**2 + bends)


def relax(points, counts, radii, grid, margins, params: FlexParams, *, contacts=False,
          gap=0.0, progress=None, re_place=None) -> FlexResult:  # fmt: skip
    """Relax fibers as elastic rods from their rest shape ``points (V, 3)`` (see the
    module notes); ``margins (F,)``: how deep inside each vertex must stay. Under gravity
    with ``params.drop`` they are laid down one at a time (``lay_down.lay_down``, which
    keeps the lengths, the wall and the allowance as it goes, and with ``re_place`` lays
    down again from new poses those that found no room); with contacts, no gravity,
    ``params.insert`` and ``re_place(bad, points)`` (new poses for the fibers ``bad``, in
    place) they are inserted one at a time (``lay_down.insert``). Otherwise under gravity
    the fibers fall and settle for ``params.iterations`` steps at most; where they are
    left overlapping they relax with it eased (``SETTLED_WEIGHT``) for up to
    ``SETTLED_STEPS`` more, so that the pile's weight leaves less overlap. It ends with the
    projections alone (``_Relaxation.finish``) on the fibers left bent beyond
    ``params.allowance`` or stretched: the wall wins, then the segments' lengths, then the
    allowance (``FlexResult.bend_excess_deg`` says by how much it is missed)."""
    t0 = time.perf_counter()
    radii = np.ascontiguousarray(radii, np.float64)
    if len(radii) and radii.min() <= 0:
        raise FiberfillError("--flex needs fibers of radius > 0 (they touch by their radii)")
    run = _Relaxation(points, counts, radii, grid, margins, params, contacts, gap)
    one_by_one = _one_by_one(params, contacts, re_place)
    if one_by_one:
        # Laid down or inserted: the contacts are projections, so no contact stiffness
        # shortens the step.
        eta = _steps(radii, run.seg_len, run.kb, run.kt, 0.0)
        still = _still(run.tol, eta, radii, params, params.up)
        if one_by_one == "drop":
            converged, steps = lay_down(run, eta, still, progress, re_place)
        else:
            converged, steps = insert(run, eta, still, re_place, progress)
    else:
        converged, steps = run.steps(params.iterations, params.up, progress)
    if params.up is not None and not one_by_one and run.depth.max(initial=0.0) > 0:
        run.prev[...] = run.x
        run.gravity_scale = SETTLED_WEIGHT
        converged, more = run.steps(SETTLED_STEPS, params.up, None)
        steps += more
    if not one_by_one:  # the lay-down and the insertion have kept them as they went
        converged = run.finish(FINISH_ROUNDS) and converged
    x, offsets, rest, seg_len = run.x, run.offsets, run.rest, run.seg_len
    energy, _ = _fk.flex_energy(x, offsets, rest, run.kb, run.kt, run.kl, run.allow)
    change = np.degrees(np.abs(_fk.flex_rest(x, offsets)[0] - rest[0]))
    bend = np.maximum.reduceat(change, offsets[:-1]) if len(radii) else np.zeros(0)
    stretch = _stretch(x, offsets, seg_len)
    # Never written stretched: a fiber the cap left longer or shorter goes back to the
    # shape it came in with (the misfit policy then takes it if it sticks out).
    over = np.flatnonzero(stretch > STRETCH_LIMIT)
    if len(over):
        rows = vertex_index(offsets, run.counts, over)
        x[rows] = np.asarray(points, np.float64)[rows]
        stretch[over], bend[over], energy[over] = 0.0, 0.0, 0.0
        log.info("flex: %d fibers still stretched at the cap keep their rigid shape", len(over))
    # Converged: the bends within the allowance too (where the wall left some beyond, no).
    beyond = bend.max(initial=0.0) - params.allowance
    converged = converged and (params.allowance >= 180.0 or beyond <= math.degrees(BEND_SLACK))
    seconds = time.perf_counter() - t0
    log.info("flex: %d fibers, %d steps (%s), largest bend change %.1f deg (allowance %g), "
             "stretch %.2g, %.2f s", len(radii), steps,
             "converged" if converged else "not converged", bend.max(initial=0.0),
             params.allowance, stretch.max(initial=0.0), seconds)  # fmt: skip
    reverted = np.zeros(len(radii), bool)
    reverted[over] = True
    return FlexResult(x, steps, converged, energy, bend, stretch, run.depth, run.prot, seconds,
                      reverted=len(over), allowance=params.allowance,
                      reverted_fibers=reverted, unplaced=run.unplaced)  # fmt: skip


def _one_by_one(params, contacts, re_place):
    """How ``relax`` moves the fibers: ``"drop"`` (laid down, under gravity with ``drop``),
    ``"insert"`` (inserted, with contacts and no gravity, with ``insert`` and a
    ``re_place``), or ``""`` (every fiber at once)."""
    if params.up is not None:
        return "drop" if params.drop else ""
    return "insert" if contacts and params.insert and re_place is not None else ""


class _Relaxation:
    """The state of one ``relax``: the fibers, their rest, the steps and the weights."""

    def __init__(self, points, counts, radii, grid, margins, params, contacts, gap):
        self.counts = np.asarray(counts, np.int64)
        self.offsets = offsets = fiber_offsets(self.counts)
        self.x = np.array(points, np.float64, order="C")
        self.radii, self.grid, self.margins, self.params = radii, grid, margins, params
        self.contacts, self.gap = contacts, gap
        self.rest = _fk.flex_rest(self.x, offsets)
        self.seg_len = _rest_lengths(self.x, offsets)
        self.kb, self.kt = params.stiffness, TWIST_RATIO * params.stiffness
        self.kl, self.allow = LIMIT_RATIO * params.stiffness, math.radians(params.allowance)
        self.limit_w = np.zeros(len(self.counts))
        self.extra = _EXTRA * float(radii.mean()) if len(radii) else 0.0
        self.pad = radii + 0.5 * segment_lengths(self.x, offsets) + self.extra
        self.cell = float(2 * radii.max() + gap + 2 * self.seg_len.max()) if len(radii) else 1.0
        self.prev, self.out = self.x.copy(), np.empty_like(self.x)
        self.tol = params.tolerance * float(radii.min()) if len(radii) else 0.0
        self.weight = np.ones(len(self.counts))
        self.depth, self.prot = np.zeros(len(self.counts)), np.zeros(len(self.counts))
        # What each fiber's last step left: its largest stretch and bend beyond the allowance.
        self.strain, self.excess = np.zeros(len(self.counts)), np.zeros(len(self.counts))
        self.gravity_scale = 1.0
        # Laid down or inserted: the fibers that found no room (lay_down.py).
        self.unplaced = np.zeros(len(self.counts), bool)

    def lengths_kept(self) -> bool:
        """Every segment within ``STRETCH_LIMIT`` of its rest length (the wall's and the
        contacts' projections change them; the length sweeps restore them over steps)."""
        return bool(_stretch(self.x, self.offsets, self.seg_len).max(initial=0.0)
                    <= STRETCH_LIMIT)  # fmt: skip

    def finish(self, rounds: int) -> bool:
        """Projections alone (no step, no gravity, no contacts) on the fibers the steps left
        stretched or bent beyond the allowance: what a pile's weight or the iteration cap
        left squeezed or bent. First the bends, the lengths and the wall by turns, then the
        lengths and the wall alone, so that the wall wins, then the lengths, then the
        allowance; returns whether every segment keeps its length."""
        if self.allow < math.pi:
            self._project(rounds, self.allow)
        self._project(rounds, math.pi)
        return self.lengths_kept()

    def steps(self, iterations, up, progress) -> tuple[bool, int]:
        """Up to ``iterations`` steps, with gravity down ``up`` (None: none); returns
        ``(converged, steps)``."""
        p, radii = self.params, self.radii
        # The gradient of gravity's energy weight * height / r: the kernel steps against it.
        gravity = np.zeros(3) if up is None else self.gravity_scale * p.weight * np.asarray(up)
        eta = _steps(radii, self.seg_len, self.kb, self.kt, self.weight, self.kl * self.limit_w)
        fall = self._fall(eta)
        still = _still(self.tol, eta, radii, p, up)
        everyone = np.arange(len(self.counts), dtype=np.int64)
        which = everyone
        mids, hsh = snapshot(self.x, self.offsets, self.pad, self.cell)
        for step in range(1, iterations + 1):
            # Every REFRESH steps all fibers, between them only those still moving or touching.
            full = step % REFRESH == 1 or REFRESH == 1
            if full:
                which = everyone
            if self.contacts and step > 1:
                mids, hsh = snapshot(self.x, self.offsets, self.pad, self.cell)
            self.out[...] = self.x
            _, depth, prot, moved, strain, excess = self._kernel(
                which, mids, hsh, self.contacts, self.kl * self.limit_w, self.allow, gravity,
                eta, fall, p.momentum, False,
            )  # fmt: skip
            self.prev[...] = self.x
            self.x, self.out = self.out, self.x
            self.depth[which], self.prot[which] = depth, prot
            self.strain[which], self.excess[which] = strain, excess
            # Done when nothing overlaps, is stretched or bent beyond the allowance and, under
            # gravity, nothing moves any more: no fiber moves a tenth of what it would
            # falling freely (or ``tolerance`` radii).
            touching = depth > 0.0
            # Without gravity a fiber the wall squeezed is not done until its bends have
            # given its segments back their lengths (under gravity ``finish`` does that),
            # nor one bent beyond the allowance until the barrier has brought it back (which
            # keeps it moving between the steps that look at every fiber).
            beyond = excess > BEND_SLACK
            strained = beyond | (up is None) & (strain > STRETCH_LIMIT)
            busy = (moved >= still[which]) | touching | beyond
            # Under gravity a fiber starts at rest: give it REFRESH steps to gather speed.
            settled = up is None or (step > 2 * REFRESH and not busy.any())
            if full and not touching.any() and not strained.any() and settled:
                return True, step
            if full:  # a contact that lasts grows stiffer (and its fiber's step shorter)
                self.weight = np.where(depth > 0.0, np.minimum(2.0 * self.weight, _MOST_WEIGHT),
                                       np.maximum(1.0, 0.5 * self.weight))  # fmt: skip
                w = self.limit_w
                self.limit_w = np.where(excess > BEND_SLACK, np.clip(2.0 * w, 1.0, LIMIT_MOST),
                                        np.where(w > 1.0, 0.5 * w, 0.0))  # fmt: skip
                eta = _steps(radii, self.seg_len, self.kb, self.kt, self.weight,
                             self.kl * self.limit_w)  # fmt: skip
                fall = self._fall(eta)
                still = _still(self.tol, eta, radii, p, up)
            which = which[busy]
            if progress is not None and step % 50 == 0:
                progress(step / iterations)
        return False, iterations

    def _kernel(self, which, mids, hsh, contacts, limit, allow, gravity, eta, fall, momentum,
                project_only):  # fmt: skip
        """One ``flex_step`` of the fibers ``which`` into ``self.out`` (4 rounds of the
        projections), against the snapshot ``mids``, ``hsh``."""
        return _fk.flex_step(
            self.x, self.prev, self.out, self.offsets, which, mids, *hsh.args(), self.radii,
            self.gap, self.extra, contacts, self.margins, self.grid.values, self.grid.origin,
            float(self.grid.h), self.rest, self.seg_len, self.kb, self.kt, limit, allow,
            gravity, eta, self.weight, fall, momentum, 4, project_only,
        )  # fmt: skip

    def _fall(self, eta):
        """Gravity's weight on each fiber ``(F,)``: its contact weight, times what its
        barrier took off its step ``eta``, so that a fiber held at its allowance falls as
        fast as one that is not (1 where the barrier is off)."""
        return self.weight * (_steps(self.radii, self.seg_len, self.kb, self.kt, self.weight) / eta)

    def _project(self, most, allow) -> None:
        """Up to ``most`` calls of the step's projections alone (no descent, no momentum,
        no contacts) on the fibers the steps left stretched or bent beyond ``allow``
        (radians; pi: the lengths and the wall alone): with nothing pushing, the bends, the
        lengths and the wall settle on a shape that honours all three where there is one."""
        bends = allow < math.pi
        which = np.flatnonzero((self.strain > STRETCH_LIMIT) | bends & (self.excess > BEND_SLACK))
        mids, hsh = snapshot(self.x, self.offsets, self.pad, self.cell)
        none = np.zeros(len(self.counts))  # eta, the barrier, gravity's weight: nothing moves
        for _ in range(most if len(which) else 0):
            self.out[...] = self.x
            _, _, prot, _, strain, excess = self._kernel(
                which, mids, hsh, False, none, allow, np.zeros(3), none, none, 0.0, True
            )
            self.x, self.out = self.out, self.x
            self.prot[which], self.strain[which] = prot, strain
            if bends:
                self.excess[which] = excess
            which = which[(strain > STRETCH_LIMIT) | bends & (excess > BEND_SLACK)]
            if not len(which):
                break
        self.prev[...] = self.x


def _still(tol, eta, radii, params, up):
    """Each fiber's largest move in a step ``(F,)`` that counts as resting: ``tol``, and
    under gravity at most a tenth of its free fall's (``eta weight / r / (1 - beta)``)."""
    if up is None:
        return np.full(len(radii), tol)
    fall = eta * params.weight / radii / (1.0 - params.momentum)
    return np.minimum(tol, 0.1 * fall)


def _segments(points, offsets):
    """``(V,)``: the length of the segment from each vertex to the next of its fiber (0 at a
    fiber's last vertex)."""
    seg = np.append(np.linalg.norm(np.diff(points, axis=0), axis=1), 0.0)
    seg[offsets[1:] - 1] = 0.0
    return seg


def _rest_lengths(points, offsets):
    """Each fiber's mean segment length ``(F,)`` (a crimped fiber's are all equal)."""
    return np.add.reduceat(_segments(points, offsets), offsets[:-1]) / (np.diff(offsets) - 1)


def _stretch(points, offsets, seg_len):
    """Each fiber's largest ``abs(segment length / rest length - 1)``."""
    fiber = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    rel = np.abs(_segments(points, offsets) / seg_len[fiber] - 1.0)
    rel[offsets[1:] - 1] = 0.0
    return np.maximum.reduceat(rel, offsets[:-1])


#: The measures of deformation a flexible fill records (against each fiber's own crimped
#: rest shape, which a saved aggregate no longer holds): ``stats``' ``deformation``.
DEFORMATION_KEYS = ("flex_bend_max_deg", "flex_bend_mean_deg", "flex_bend_excess_deg",
                    "flex_stretch_max", "flex_energy_mean", "flex_steps",
                    "flex_converged")  # fmt: skip


def deformation(measures: dict) -> dict | None:
    """The bend, stretch and energy of a flexible fill from its ``measures``; None for rigid
    fibers."""
    got = {k: measures[k] for k in DEFORMATION_KEYS if measures.get(k) is not None}
    return got or None


def flex_params(flex, settle, allowance=None) -> FlexParams | None:
    """``fill``'s ``flex`` (a stiffness or FlexParams), ``settle`` (an up direction, or
    True for y) and ``flex_allowance`` (degrees, or None for FlexParams' own) as one
    FlexParams; None where neither ``flex`` nor ``settle`` is given (an allowance alone is
    refused: it applies to fibers that bend)."""
    if flex is None and settle in (None, False):
        if allowance is not None:
            raise FiberfillError(
                f"flex allowance {allowance!r} applies to fibers that bend; give --flex "
                "STIFFNESS or --settle too"
            )
        return None
    if isinstance(flex, FlexParams):
        p = flex
    elif flex is None:
        p = FlexParams()
    else:
        p = FlexParams(stiffness=flex)
    if settle not in (None, False):
        p = dataclasses.replace(p, up=parse_up("y" if settle is True else settle))
    if allowance is not None:
        p = dataclasses.replace(p, allowance=allowance)
    return p
