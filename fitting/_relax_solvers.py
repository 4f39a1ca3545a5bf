"""Force-driven optimisers for `relax`: FIRE and ASE-style L-BFGS, one step at a time.

Both work on an (m, d) array of "rows" (atoms, plus three cell rows in a cell relaxation)
and the matching generalised forces (minus the gradient, already projected by the
constraints).  Each step proposes a displacement; the driver adds it, projects the positions
and evaluates the new forces, so the solvers never see the energy function and run inside
one `lax.while_loop` (and under `vmap` for batches).  `tangent(v)` makes any direction
admissible (fixed atoms, active walls: no normal component where the forces press an atom
onto a wall, no outward one elsewhere on it), which keeps velocities and quasi-Newton steps
feasible; `tangent(None)` returns a code of the active set per row ((m,) uint32, or None
without constraints), which L-BFGS can watch to restart its memory when the set changes.

The step is scaled so that no row moves more than `maxstep` (ASE's `determine_step` for
L-BFGS; for FIRE this per-atom cap replaces ASE's cap on the norm of the whole step): the
guard that keeps a large force early on from throwing atoms across the system.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, UInt32

from opifex.geometry._numerics import eps, safe_norm


def cap_step(dx: Float[Array, "m d"], maxstep: Array) -> Float[Array, "m d"]:
    """Scale `dx` so its longest row is at most `maxstep` (direction kept)."""
    longest = jnp.max(safe_norm(dx))
    return dx * jnp.minimum(1.0, maxstep / jnp.maximum(longest, jnp.finfo(dx.dtype).tiny))


def _positive(name: str):
    def convert(x):
        arr = jnp.asarray(x, dtype=float)
        if arr.shape != () or (not isinstance(arr, jax.core.Tracer) and not bool(arr > 0)):
            raise ValueError(f"{name} must be a positive number, got {x!r}")
        return arr

    return convert


def _fraction(name: str):
    def convert(x):
        arr = jnp.asarray(x, dtype=float)
        if arr.shape != () or (not isinstance(arr, jax.core.Tracer) and not (0 < float(arr) < 1)):
            raise ValueError(f"{name} must lie in (0, 1), got {x!r}")
        return arr

    return convert


class FIREState(NamedTuple):
    velocity: Float[Array, "m d"]
    dt: Float[Array, ""]
    alpha: Float[Array, ""]
    n_downhill: Int[Array, ""]  # consecutive steps with P = f . v > 0
    started: Bool[Array, ""]


class FIRE(eqx.Module):
    """FIRE, the fast inertial relaxation engine: damped dynamics steered downhill.

    Bitzek, Koskinen, Gähler, Moseler & Gumbsch, "Structural relaxation made simple", Phys.
    Rev. Lett. 97, 170201 (2006), with ASE's defaults and update order: mix the velocity
    toward the force direction, v <- (1 - a) v + a |v| f / |f|, when P = f . v > 0 (after
    `n_min` such steps grow dt by `f_inc` up to `dtmax` and shrink a by `f_a`); otherwise
    stop (v = 0), shrink dt by `f_dec` and reset a; then v <- v + dt f and the step dt v,
    capped at `maxstep` per atom.  Unit masses (a minimiser, not dynamics).
    """

    dt: Float[Array, ""] = eqx.field(default=0.1, converter=_positive("FIRE dt"))
    maxstep: Float[Array, ""] = eqx.field(default=0.2, converter=_positive("FIRE maxstep"))
    dtmax: Float[Array, ""] = eqx.field(default=1.0, converter=_positive("FIRE dtmax"))
    n_min: int = eqx.field(default=5, static=True)
    f_inc: Float[Array, ""] = eqx.field(default=1.1, converter=_positive("FIRE f_inc"))
    f_dec: Float[Array, ""] = eqx.field(default=0.5, converter=_fraction("FIRE f_dec"))
    a_start: Float[Array, ""] = eqx.field(default=0.1, converter=_fraction("FIRE a_start"))
    f_a: Float[Array, ""] = eqx.field(default=0.99, converter=_fraction("FIRE f_a"))

    def __check_init__(self):
        if not isinstance(self.n_min, int) or isinstance(self.n_min, bool) or self.n_min < 0:
            raise ValueError(f"FIRE n_min must be an int >= 0, got {self.n_min!r}")

    def init(self, x: Float[Array, "m d"], f: Float[Array, "m d"]) -> FIREState:
        dtype = x.dtype
        return FIREState(
            jnp.zeros_like(x),
            self.dt.astype(dtype),
            self.a_start.astype(dtype),
            jnp.int32(0),
            jnp.asarray(False),
        )

    def window(self, state: FIREState) -> Int[Array, ""]:
        """FIRE has one code path (see `LBFGS.window`)."""
        return jnp.int32(0)

    def step(
        self,
        state: FIREState,
        x: Float[Array, "m d"],
        f: Float[Array, "m d"],
        tangent: Callable,
        frozen: Bool[Array, ""] | bool = False,
        window: Int[Array, ""] | None = None,
    ) -> tuple[Float[Array, "m d"], FIREState]:
        """Propose dx from the iterate x with forces f; with `frozen` (a structure of a batch
        that has stopped) the state comes back unchanged (`window` is ignored)."""
        dtype, frozen = x.dtype, jnp.asarray(frozen, bool)
        v, dt, a, n_down = state.velocity, state.dt, state.alpha, state.n_downhill
        power = jnp.sum(f * v)
        downhill = state.started & (power > 0)
        f_norm, v_norm = jnp.sqrt(jnp.sum(f * f)), jnp.sqrt(jnp.sum(v * v))
        mixed = (1 - a) * v + a * v_norm * f / jnp.maximum(f_norm, jnp.finfo(dtype).tiny)
        accelerate = downhill & (n_down > self.n_min)
        v = jnp.where(downhill, mixed, jnp.zeros_like(v))
        dt = jnp.where(
            accelerate,
            jnp.minimum(dt * self.f_inc.astype(dtype), self.dtmax.astype(dtype)),
            jnp.where(downhill | ~state.started, dt, dt * self.f_dec.astype(dtype)),
        )
        a = jnp.where(
            accelerate,
            a * self.f_a.astype(dtype),
            jnp.where(downhill | ~state.started, a, self.a_start.astype(dtype)),
        )
        n_down = jnp.where(downhill, n_down + 1, 0).astype(jnp.int32)
        v = tangent(v + dt * f)
        dx = cap_step(dt * v, self.maxstep.astype(dtype))
        new = FIREState(v, dt, a, n_down, jnp.asarray(True))
        # the state is a few numbers per atom: selecting all of it is cheap
        state = jax.tree_util.tree_map(lambda o, n: jnp.where(frozen, o, n), state, new)
        return jnp.where(frozen, 0.0, dx), state


def _signature(tangent: Callable, x: Array) -> Array:
    """The active-set codes `tangent(None)` reports, (m,) uint32 (zero without constraints:
    the identity `tangent` returns None)."""
    code = tangent(None)
    if code is None:
        return jnp.zeros(x.shape[0], jnp.uint32)
    return jnp.broadcast_to(jnp.asarray(code, jnp.uint32), x.shape[:1])


class LBFGSState(NamedTuple):
    s: Float[Array, "k N"]  # a ring buffer of pairs: slot `head` is written next
    y: Float[Array, "k N"]
    r_inv: Float[Array, "k k"]  # R^-1 in slot order, except the row and column of `pending_slot`
    pending: Float[Array, " k"]  # the column of R^-1 of the newest pair, not yet in r_inv
    pending_slot: Int[Array, ""]  # its slot (k: none)
    sy: Float[Array, " k"]  # s_i . y_i (the diagonal D of R)
    gamma: Float[Array, ""]  # H0 = gamma I of the last step
    rsg: Float[Array, " k"]  # R^-1 S f_prev over the live slots (zero elsewhere)
    head: Int[Array, ""]
    count: Int[Array, ""]  # the pairs in the `count` slots before `head` are live
    x_prev: Float[Array, "m d"]
    f_prev: Float[Array, "m d"]
    started: Bool[Array, ""]
    resets: Int[Array, ""]
    signature: UInt32[Array, " m"]  # the active set of the last step (`tangent(None)`)


def _live(head: Array, count: Array, k: int) -> Bool[Array, " k"]:
    """Which slots of the ring hold one of the `count` newest pairs."""
    age = jnp.mod(head - 1 - jnp.arange(k), k)  # 0 for the newest pair
    return age < count


class LBFGS(eqx.Module):
    """Limited-memory BFGS on the forces, in the manner of ASE's `LBFGS` (no line search).

    The direction is p = H f with H the L-BFGS inverse Hessian from the last `memory` pairs
    s = x_k - x_{k-1}, y = f_{k-1} - f_k (Nocedal, Math. Comp. 35, 773 (1980); Nocedal &
    Wright, *Numerical Optimization*, 2nd ed., Alg. 7.4) on top of H0 = gamma I.  With
    `scale_h0=True` (default) gamma = s.y / y.y of the newest pair (Nocedal & Wright eq.
    7.20; 1 / `alpha` before the first pair); `scale_h0=False` keeps gamma = 1 / `alpha`
    throughout, exactly ASE's choice.  The scaled H0 is what makes the method robust without
    a line search: from LJ38's global minimum plus 0.1 sigma noise it reaches fmax = 1e-5 in
    51-58 steps instead of ASE's 118-169, and with memory=20 or maxstep=0.5 ASE's fixed H0
    diverges (measured both in ASE 3.30 and here) while the scaled one converges.

    H f is evaluated in the compact form of Byrd, Nocedal & Schnabel, Math. Program. 63, 129
    (1994), Thm. 2.2: `H = gI + [S gY] [[R^-T (D + g Y^T Y) R^-1, -R^-T], [-R^-1, 0]] [S gY]^T`
    (R the upper triangle of S^T Y, D its diagonal): matrix-vector products instead of the
    two-loop recursion's 2k dependent steps.  The step is written for memory traffic, which
    is what a batch of relaxations pays for (64 LJ38 structures with memory 100 hold 17 MB
    of pairs; a step of such a batch took 5-7 ms when the memory was shifted and selected
    whole every step, and takes 0.8-1.0 ms now, 0.5 ms over the first 32 slots, measured
    on a shared 2-core CPU):

    - the pairs live in a ring buffer: a new pair overwrites one slot (the oldest once the
      memory is full) in place, and nothing is shifted.  The products do not depend on the
      order of the pairs as long as R^-1 is kept in the same slot order.  Dropping the
      oldest pair deletes its row and column of R^-1 (the leading block of a triangular
      inverse); appending one gives it the column -R^-1 r / d and the row
      (0, ..., 0, 1 / d) (block inverse of a triangular matrix), r_i = s_i . y_new,
      d = s_new . y_new.  That column is kept aside for one step (`pending`), folded into
      the products, and written into R^-1 at the start of the next step, so every buffer is
      written before it is read within a step and XLA updates it in place (a buffer read
      before its in-place update is copied whole).  Slots outside the live window are
      masked, so clearing the memory is count = 0;
    - six products per step: S f, R^-1 (S f), Y^T c, Y (Y^T c - f) (the two Y terms of the
      formula in one product), R^-T v and S^T p.  The new column needs no product of its
      own: r = S f_prev - S f on the pairs that stay, so R^-1 r = c_prev - R^-1 S f with
      c_prev = R^-1 S f_prev last step's c (kept in the state, `rsg`);
    - until the memory fills the live pairs are slots 0..count-1 (a cleared memory restarts
      at slot 0), so the products read only the first 32 slots while those hold every live
      pair (`windows()`, chosen by `lax.switch`).  A batch passes the widest window any of
      its running structures needs (`window`), unbatched, so that one branch runs.

    XLA's triangular solve would cost 0.5 s of compile time here.  The step p * damping is
    capped at `maxstep` per atom.  The memory is cleared when a pair has no positive
    curvature (y . s <= eps |y| |s|, possible when constraints switch on or off) or when p
    is not a descent direction (then p = f / alpha); ASE keeps such pairs, which can make H
    indefinite.

    Under walls the direction is made admissible by the driver's `tangent` (no component
    along the normals of the pieces an atom is pressed onto, none outward on other active
    ones, and a step into the pressed ones that the position projection takes back, which
    keeps atoms on curved walls; see `fitting._atom_constraints.AbstractWall`).  The pairs
    are kept when the active set changes, as L-BFGS-B keeps them (Byrd, Lu, Nocedal & Zhu,
    SIAM J. Sci. Comput. 16, 1190 (1995)); the pair across a change, whose y holds the jump
    of the projected force, is kept only if it passes the curvature test.
    `restart_on_active_change=True` instead clears the memory whenever the active set
    (`tangent(None)`) changes, keeping the last H0 scale.  Measured on 8 random starts each
    (fmax 1e-4, 2000 steps): 20 LJ atoms pulled onto a sphere, 13 and 20 pulled into a box,
    all converged either way, in 52-233 steps kept and 62-295 restarted (with H0 = I / alpha
    after each restart instead only 6/8 and 4/8 of the box cases converged): the sets change
    at a third of the steps there, and the pairs mostly measure the atoms' interactions,
    which the walls do not change.
    """

    memory: int = eqx.field(default=100, static=True)
    maxstep: Float[Array, ""] = eqx.field(default=0.2, converter=_positive("LBFGS maxstep"))
    alpha: Float[Array, ""] = eqx.field(default=70.0, converter=_positive("LBFGS alpha"))
    damping: Float[Array, ""] = eqx.field(default=1.0, converter=_positive("LBFGS damping"))
    scale_h0: bool = eqx.field(default=True, static=True)
    restart_on_active_change: bool = eqx.field(default=False, static=True)

    def __check_init__(self):
        if not isinstance(self.memory, int) or isinstance(self.memory, bool) or self.memory < 1:
            raise ValueError(f"LBFGS memory must be a positive int, got {self.memory!r}")
        if not isinstance(self.scale_h0, bool):
            raise ValueError(f"LBFGS scale_h0 must be a bool, got {self.scale_h0!r}")
        if not isinstance(self.restart_on_active_change, bool):
            raise ValueError(
                "LBFGS restart_on_active_change must be a bool, got "
                f"{self.restart_on_active_change!r}"
            )

    def init(self, x: Float[Array, "m d"], f: Float[Array, "m d"]) -> LBFGSState:
        k, size = self.memory, x.size
        zeros = jnp.zeros((k, size), x.dtype)
        return LBFGSState(
            s=zeros,
            y=zeros,
            r_inv=jnp.eye(k, dtype=x.dtype),
            pending=jnp.zeros(k, x.dtype),
            pending_slot=jnp.int32(k),
            sy=jnp.zeros(k, x.dtype),
            gamma=jnp.ones((), x.dtype) / self.alpha.astype(x.dtype),
            rsg=jnp.zeros(k, x.dtype),
            head=jnp.int32(0),
            count=jnp.int32(0),
            x_prev=x,
            f_prev=f,
            started=jnp.asarray(False),
            resets=jnp.int32(0),
            signature=jnp.zeros(x.shape[0], jnp.uint32),
        )

    def windows(self) -> tuple[int, ...]:
        """The static slot-prefix widths the products are evaluated over: 32 and the whole
        memory (each width is a copy of the products in the compiled program, about 0.3 s
        of compile time on CPU; a second narrow width, 64, saved little more)."""
        return (32, self.memory) if self.memory > 32 else (self.memory,)

    def window(self, state: LBFGSState) -> Int[Array, ""]:
        """Index into `windows()` of the narrowest prefix of slots that holds every pair the
        next step can use: until the memory first fills (after a clear) the live pairs are
        slots 0..count-1 and the next one goes to slot count."""
        needed = jnp.where(state.count >= self.memory, self.memory, state.count + 1)
        return jnp.sum(jnp.asarray(self.windows()[:-1]) < needed).astype(jnp.int32)

    @staticmethod
    def _products(width, k, state, s, y, r_inv, sy, g, d, gamma, masks):
        """The new pending column, R^-1 S g (kept for the next step) and H g, over the slot
        prefix 0..width-1 (which holds every live pair; see `window`); the vectors come
        back padded to k slots."""
        live, kept, unsettled = (m[:width] for m in masks)
        s, y, r_inv, sy = s[:width], y[:width], r_inv[:width, :width], sy[:width]
        c_prev = state.rsg[:width]
        a = jnp.where(live, s @ g, 0.0)
        a_new = jnp.sum(jnp.where(unsettled, a, 0.0))
        u = r_inv @ jnp.where(unsettled, 0.0, a)
        # the new column needs R^-1 r with r_i = s_i . y_new = s_i . f_prev - s_i . f over
        # the pairs that stay: last step's R^-1 S f_prev (c_prev) less u.  (When the memory
        # is full the oldest pair is dropped, but its column of R^-1 is e_old / d_old, so
        # its share lands in its own row, which becomes the new pair's.)
        r_r = c_prev - u
        pending = jnp.where(unsettled, 1.0 / d, jnp.where(kept, -r_r / d, 0.0))
        # c = R^-1 a, with the new pair's column from `pending`
        c = jnp.where(live, jnp.where(unsettled, 0.0, u) + pending * a_new, 0.0)
        y_c = y.T @ c
        # (D + g Y^T Y) c - g Y^T f, with one product by Y
        v = sy * c + gamma * jnp.where(live, y @ (y_c - g), 0.0)
        rt_v = r_inv.T @ jnp.where(unsettled, 0.0, v)
        p1 = jnp.where(live, jnp.where(unsettled, jnp.dot(pending, v), rt_v), 0.0)
        h_g = gamma * g + s.T @ p1 - gamma * y_c
        pad = lambda t: jnp.pad(t, (0, k - width))  # noqa: E731
        return pad(pending), pad(c), h_g

    def step(
        self,
        state: LBFGSState,
        x: Float[Array, "m d"],
        f: Float[Array, "m d"],
        tangent: Callable,
        frozen: Bool[Array, ""] | bool = False,
        window: Int[Array, ""] | None = None,
    ) -> tuple[Float[Array, "m d"], LBFGSState]:
        """Propose dx from the iterate x with forces f.

        `frozen` (a structure of a batch that has stopped): the state comes back unchanged.
        `window`: an index into `windows()` at least `window(state)` (a batch passes the
        largest over its structures, unbatched, so that only that branch runs); None: the
        structure's own."""
        dtype, frozen = x.dtype, jnp.asarray(frozen, bool)
        k = self.memory
        slots = jnp.arange(k)
        if window is None:
            window = self.window(state)
        s_new = (x - state.x_prev).ravel()
        y_new = (state.f_prev - f).ravel()
        curvature = jnp.dot(s_new, y_new)
        good = curvature > eps(dtype) * safe_norm(s_new) * safe_norm(y_new)
        # optionally a new active set (an atom reached a wall, left it, slid onto an edge)
        # restarts the memory: see `restart_on_active_change`
        if self.restart_on_active_change:
            signature = _signature(tangent, x)
            switched = state.started & jnp.any(signature != state.signature)
        else:
            signature, switched = state.signature, jnp.asarray(False)
        push = state.started & good & ~switched & ~frozen
        reset = state.started & (~good | switched) & ~frozen
        # a pair that is not pushed may have d <= 0: replace it by harmless ones (discarded)
        s_new = jnp.where(push, s_new, 1.0)
        y_new = jnp.where(push, y_new, 1.0)
        d = jnp.dot(s_new, y_new)

        # settle last step's pair into R^-1, then write the new pair (slot k: dropped)
        settle = jnp.where(frozen, k, state.pending_slot)
        corner = jnp.where(slots == settle, state.pending, 0.0)
        r_inv = state.r_inv.at[:, settle].set(state.pending, mode="drop")
        r_inv = r_inv.at[settle, :].set(corner, mode="drop")
        h = state.head
        at = jnp.where(push, h, k)
        s = state.s.at[at].set(s_new, mode="drop")
        y = state.y.at[at].set(y_new, mode="drop")
        sy = jnp.where(slots == at, d, state.sy)
        kept = _live(h, state.count, k) & (slots != h)  # the older pairs that stay
        count = jnp.where(push, jnp.minimum(state.count + 1, k), state.count)
        count = jnp.where(reset, 0, count)
        # a cleared memory restarts at slot 0 (so the live slots are 0..count-1 until the
        # memory first fills)
        head = jnp.where(push, jnp.mod(h + 1, k), jnp.where(reset, 0, h))
        live = _live(head, count, k)
        # H0 = gamma I from the newest pair (kept from the step that pushed it)
        fixed = 1.0 / self.alpha.astype(dtype)
        yy = jnp.dot(y_new, y_new)
        gamma = jnp.where(push, d / jnp.where(yy > 0, yy, 1.0), state.gamma)
        if not self.scale_h0:
            gamma = fixed
        gamma = jnp.where(count > 0, gamma, jnp.where(switched, state.gamma, fixed))
        masks = (live, kept, slots == at)  # at: the new pair's row and column are `pending`
        operands = (state, s, y, r_inv, sy, f.ravel(), d, gamma, masks)
        branches = [partial(self._products, w, k) for w in self.windows()]
        if len(branches) == 1:
            pending, rsg, h_g = branches[0](*operands)
        else:
            pending, rsg, h_g = jax.lax.switch(window, branches, *operands)

        p = tangent(h_g.reshape(f.shape))
        descent = jnp.sum(p * f) > 0
        fallback = f / self.alpha.astype(dtype)  # f is already projected
        p = jnp.where(descent, p, fallback)
        clear = ~descent & ~frozen
        resets = state.resets + (reset | clear).astype(jnp.int32)
        dx = cap_step(p, self.maxstep.astype(dtype)) * self.damping.astype(dtype)
        keep = lambda old, new: jnp.where(frozen, old, new)  # noqa: E731
        new_state = LBFGSState(
            s=s,
            y=y,
            r_inv=r_inv,
            pending=keep(state.pending, pending),
            pending_slot=keep(state.pending_slot, at).astype(jnp.int32),
            sy=sy,
            gamma=keep(state.gamma, gamma),
            rsg=keep(state.rsg, rsg),
            head=jnp.where(clear, 0, head).astype(jnp.int32),
            count=jnp.where(clear, 0, count).astype(jnp.int32),
            x_prev=keep(state.x_prev, x),
            f_prev=keep(state.f_prev, f),
            started=state.started | ~frozen,
            resets=resets,
            signature=keep(state.signature, signature),
        )
        return jnp.where(frozen, 0.0, dx), new_state
