"""The compiled observations, reward terms and done flags, parallel over environments.

Every kernel here runs its environments in parallel (numba ``prange``) from
``_kernels.PARALLEL_MIN_BATCH`` environments on, in the main thread (see
:mod:`undulating_marl.core._kernels` for threads and forked children), and serially below;
the two builds give the same numbers. The terrain queries of the height patch come from
:mod:`undulating_marl.core._terrain_kernels` (the built-in terrain kinds); the robot's
step is a motion model (:mod:`undulating_marl.core.motion`).

**Numbers.** Since ``formation_v3`` the kernels compute in the state's dtype with the
vectorisable transcendental functions of :mod:`undulating_marl.core._fastmath`; the readable numpy
reference in ``tests/reference/numpy_routes.py`` (the statement of every formula) agrees
within a stated tolerance, not bit for bit (``tests/core/test_step_kernels.py``). Until
``formation_v2`` every sin, cos, exp and arcsin was numpy's own ufunc between serial
kernels, for bit-identity with that reference, which kept most of the step on one core.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import os
import sys
from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels as TK
from undulating_marl.core import observations as obs_layout
from undulating_marl.core._fastmath import fatan, fsincos, ftanh
from undulating_marl.core._kernels import CHUNK, _jit, _numba, _pick, _twin

__all__ = ["observations", "height_patch", "slot_block", "limit_sensing", "reward_terms", "combine", "done_flags"]


# ---------------------------------------------------------------------- observations

#: Start of each part of the observation, from the layout table, in the order the
#: observation kernel indexes it (the neighbour block starts at ``FIXED``).
_OBS_PARTS = ("speed", "yaw_rate", "goal_direction", "goal_distance", "pitch", "roll", "theta", "margin",
              "slope", "leader_position", "leader_heading", "phase")
_OBS_INDEX = np.array([obs_layout.index(f) for f in _OBS_PARTS] + [obs_layout.FIXED], dtype=np.int64)


def _obs(pos: Any, psi: Any, goals: Any, v: Any, om: Any, grad: Any, pitch: Any, roll: Any, theta: Any,
         margin: Any, phase: Any, rx: Any, ry: Any, n: int, kk: int, k: int, oc: Any, ix: Any,
         out: Any) -> None:  # pragma: no cover
    """Every part of the observation but the height patch and the slots block, over flat
    (B n) arrays, chunk by chunk of robots, in the state's dtype: each quantity as a loop
    over the chunk's robots (which vectorises), then scattered into ``out``.
    ``oc``: 1 / v_max, 1 / omega_max, 1 / obs_scale, 1e-6, 1, 0."""
    total = psi.size
    inv_s = oc[2]
    one = oc[4]
    zero = oc[5]
    for c in _numba.prange((total + CHUNK - 1) // CHUNK):
        lo = c * CHUNK
        m = min(total, lo + CHUNK) - lo
        sc = np.empty((11, CHUNK), dtype=oc.dtype)  # rows: cos, sin, then the values below
        for j in range(m):
            sc[1, j], sc[0, j] = fsincos(psi[lo + j])
        for j in range(m):
            q = lo + j
            dx = goals[q, 0] - pos[q, 0]
            dy = goals[q, 1] - pos[q, 1]
            f = dx * sc[0, j] + dy * sc[1, j]
            e = dy * sc[0, j] - dx * sc[1, j]
            d = math.sqrt(f * f + e * e)
            near = d > oc[3]
            sc[3, j] = f / d if near else one
            sc[4, j] = e / d if near else zero
            sc[2, j] = ftanh(d * inv_s)
        for j in range(m):
            q = lo + j
            gx = grad[q, 0]
            gy = grad[q, 1]
            sc[5, j] = fatan(gx * sc[0, j] + gy * sc[1, j])
            sc[6, j] = fatan(gx * sc[1, j] - gy * sc[0, j])
        for j in range(m):
            q = lo + j
            lead = q - q % n
            lx = pos[lead, 0] - pos[q, 0]
            ly = pos[lead, 1] - pos[q, 1]
            sc[7, j] = ftanh((lx * sc[0, j] + ly * sc[1, j]) * inv_s)
            sc[8, j] = ftanh((lx * sc[1, j] - ly * sc[0, j]) * inv_s)
            sc[10, j], sc[9, j] = fsincos(psi[lead] - psi[q])
        for j in range(m):
            q = lo + j
            out[q, ix[0]] = v[q] * oc[0]
            out[q, ix[1]] = om[q] * oc[1]
            out[q, ix[2]] = sc[3, j]
            out[q, ix[2] + 1] = sc[4, j]
            out[q, ix[3]] = sc[2, j]
            out[q, ix[4]] = pitch[q]
            out[q, ix[5]] = roll[q]
            out[q, ix[6]] = theta[q]
            out[q, ix[7]] = margin[q]
            out[q, ix[8]] = sc[5, j]
            out[q, ix[8] + 1] = sc[6, j]
            out[q, ix[9]] = sc[7, j]
            out[q, ix[9] + 1] = sc[8, j]
            out[q, ix[10]] = sc[9, j]
            out[q, ix[10] + 1] = sc[10, j]
            ph = phase[q // n]
            for t in range(3):
                out[q, ix[11] + t] = one if t == ph else zero
            for t in range(kk, k):
                out[q, ix[12] + 3 * t] = zero
                out[q, ix[12] + 1 + 3 * t] = zero
                out[q, ix[12] + 2 + 3 * t] = zero
        for t in range(kk):
            for j in range(m):
                q = lo + j
                a = rx[q, t]
                e = ry[q, t]
                sc[2, j] = ftanh((a * sc[0, j] + e * sc[1, j]) * inv_s)
                sc[3, j] = ftanh((a * sc[1, j] - e * sc[0, j]) * inv_s)
            for j in range(m):
                q = lo + j
                out[q, ix[12] + 3 * t] = sc[2, j]
                out[q, ix[12] + 1 + 3 * t] = sc[3, j]
                out[q, ix[12] + 2 + 3 * t] = one


_OBS = _twin(_obs)


def observations(state: Any, cfg: Any) -> np.ndarray:
    """The observations of a ``step.WorldState`` under EnvConfig ``cfg``: every part of
    the layout table (:mod:`undulating_marl.core.observations`) but the height patch and
    the slots block, whose entries are left unset."""
    r, rc, p = state.robots, cfg.robot, state.pose
    nb, n = r.psi.shape
    oc = np.array([1.0 / rc.v_max, 1.0 / rc.omega_max, 1.0 / cfg.obs_scale, 1e-6, 1.0, 0.0], dtype=r.psi.dtype)
    out = np.empty((nb, n, cfg.obs_size), dtype=np.float32)
    k = cfg.n_neighbours
    kk = min(k, n - 1)
    if kk:
        _, rx, ry, _ = state.near
    else:
        rx = ry = np.zeros((nb, n, 1), dtype=r.psi.dtype)
    total = nb * n
    flat = out.reshape(total, cfg.obs_size)
    _pick(_OBS, nb)(r.pos.reshape(total, 2), r.psi.reshape(total), state.goals.reshape(total, 2),
                    r.v.reshape(total), r.omega.reshape(total), r.grad.reshape(total, 2), p.pitch.reshape(total),
                    p.roll.reshape(total), p.theta.reshape(total), p.margin.reshape(total), state.task.phase,
                    rx.reshape(total, -1), ry.reshape(total, -1), n, kk, k, oc, _OBS_INDEX, flat)
    return out


#: Robots per chunk of the height patch: the 4 x 4 samples around each of a chunk's
#: 25 points stay in the core's L1 cache from one point to the next at 64 robots, not at
#: 256 (the patch ran 1.2-1.3x as fast at 64 on gather_steep, B = 1024).
PATCH_CHUNK = 64


def _patch(pos: Any, psi: Any, z: Any, n: int, fw: Any, rt: Any, box: Any, code: int, hp: Any, base: Any,
           flat: Any, gi: Any, gf: Any, start: Any, col: int, half: Any, out: Any) -> None:  # pragma: no cover
    """The egocentric height patch, tanh((h - z) / 2 m), into ``out[:, col:col + m^2]``:
    point k of robot q at ``fw[k]`` ahead and ``rt[k]`` to the right, clipped to ``box``
    (xmin, xmax, ymin, ymax)."""
    total = psi.size
    for c in _numba.prange((total + PATCH_CHUNK - 1) // PATCH_CHUNK):
        lo = c * PATCH_CHUNK
        m = min(total, lo + PATCH_CHUNK) - lo
        sc = np.empty((5, PATCH_CHUNK), dtype=z.dtype)
        cs, sn, xs, ys, h = sc[0], sc[1], sc[2], sc[3], sc[4]
        at = np.empty(PATCH_CHUNK, dtype=np.int64)
        wt = np.empty((8, PATCH_CHUNK), dtype=z.dtype)
        cell = np.empty(PATCH_CHUNK, dtype=np.int64)
        for j in range(m):
            q = lo + j
            sn[j], cs[j] = fsincos(psi[q])
            at[j] = start[q // n]
        for k in range(fw.size):
            for j in range(m):
                q = lo + j
                xs[j] = min(max(pos[q, 0] + fw[k] * cs[j] + rt[k] * sn[j], box[0]), box[1])
                ys[j] = min(max(pos[q, 1] + fw[k] * sn[j] - rt[k] * cs[j], box[2]), box[3])
            TK.terrain_heights(code, hp, base, flat, gi, gf, at, xs, ys, m, h, wt, cell)
            for j in range(m):
                h[j] = ftanh((h[j] - z[lo + j]) * half)
            for j in range(m):
                out[lo + j, col + k] = h[j]


_PATCH = _twin(_patch)


def height_patch(pos: np.ndarray, psi: np.ndarray, z: np.ndarray, terrain: Any, fw: np.ndarray, rt: np.ndarray,
                 col: int, out: np.ndarray) -> bool:
    """Write the height patch of every robot into ``out[..., col:col + fw.size]`` (B, n,
    obs) on a compiled terrain and return True; False (nothing written) where the terrain
    has no compiled form."""
    nb, n = psi.shape
    dt = psi.dtype
    ta = TK.compiled_terrain(terrain, nb, dt)
    if ta is None:
        return False
    b = terrain.bounds
    box = np.array([b.xmin, b.xmax, b.ymin, b.ymax], dtype=dt)
    total = nb * n
    _pick(_PATCH, nb)(pos.reshape(total, 2), psi.reshape(total), z.reshape(total), n, fw.astype(dt), rt.astype(dt),
                      box, ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, ta.start, col, dt.type(0.5),
                      out.reshape(total, out.shape[-1]))
    return True


def _slots(pos: Any, c: Any, s: Any, slots: Any, inv: Any, col: int, out: Any) -> None:  # pragma: no cover
    """Every follower slot in each robot's body frame, nearest first (ties by slot index),
    as (forward, right) pairs of tanh(. / obs_scale), into ``out[..., col:]``."""
    nb, n, _ = pos.shape
    m = slots.shape[1]
    for b in _numba.prange(nb):
        key = np.empty(m, dtype=pos.dtype)
        fw = np.empty(m, dtype=pos.dtype)
        rt = np.empty(m, dtype=pos.dtype)
        order = np.empty(m, dtype=np.int64)
        for i in range(n):
            for j in range(m):
                dx = slots[b, j, 0] - pos[b, i, 0]
                dy = slots[b, j, 1] - pos[b, i, 1]
                f = dx * c[b, i] + dy * s[b, i]
                r = dx * s[b, i] - dy * c[b, i]
                fw[j] = f
                rt[j] = r
                v = f * f + r * r
                q = j  # insertion in index order, strict: a stable sort
                while q > 0 and v < key[q - 1]:
                    key[q] = key[q - 1]
                    order[q] = order[q - 1]
                    q -= 1
                key[q] = v
                order[q] = j
            for q in range(m):
                j = order[q]
                out[b, i, col + 2 * q] = ftanh(fw[j] * inv)
                out[b, i, col + 2 * q + 1] = ftanh(rt[j] * inv)


_SLOTS = _twin(_slots)


def slot_block(pos: np.ndarray, psi: np.ndarray, slots: np.ndarray, obs_scale: float, col: int,
               out: np.ndarray) -> None:
    """``step.slot_block`` into ``out[..., col:]``: ``slots`` (B, m, 2) every follower
    slot. numpy's cos and sin of the headings, so that distances round, and near-ties
    order, as in the numpy statement."""
    dt = pos.dtype
    _pick(_SLOTS, pos.shape[0])(np.ascontiguousarray(pos), np.cos(psi), np.sin(psi), np.ascontiguousarray(slots),
                                dt.type(1.0 / obs_scale), col, out)


@_jit
def _splitmix(z: Any) -> Any:  # pragma: no cover
    """splitmix64's finaliser on a uint64 (wrapping arithmetic), as ``step._splitmix``."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _sensing(near_i: Any, near_d: Any, key: Any, steps: Any, kk: int, use_range: bool, r2: float, p: float,
             col: int, out: Any) -> None:  # pragma: no cover
    """Blank (all three entries 0) each neighbour beyond the range or lost to dropout."""
    nb, n = near_d.shape[0], near_d.shape[1]
    for b in _numba.prange(nb):
        kb = np.uint64(key[b]) ^ (np.uint64(steps[b]) << np.uint64(40))
        for i in range(n):
            ki = kb ^ (np.uint64(i) << np.uint64(20))
            for q in range(kk):
                hidden = use_range and near_d[b, i, q] > r2
                if p > 0 and not hidden:
                    u = np.float64(_splitmix(ki ^ np.uint64(near_i[b, i, q])) >> np.uint64(11)) * (1.0 / 2 ** 53)
                    hidden = u < p
                if hidden:
                    out[b, i, col + 3 * q] = 0.0
                    out[b, i, col + 3 * q + 1] = 0.0
                    out[b, i, col + 3 * q + 2] = 0.0


_SENSING = _twin(_sensing)


def limit_sensing(near_i: np.ndarray, near_d: np.ndarray, key: np.ndarray, steps: np.ndarray, kk: int,
                  sensing_range: float | None, dropout: float, col: int, out: np.ndarray) -> None:
    """``step._limit_sensing`` compiled: neighbours (order ``near_i``, squared distances
    ``near_d``, (B, n, k)) beyond ``sensing_range`` or lost with probability ``dropout``
    (splitmix64 of the env's key, step, robot and neighbour) are blanked in place."""
    _pick(_SENSING, out.shape[0])(near_i, near_d, np.ascontiguousarray(key, dtype=np.uint64),
                                  np.ascontiguousarray(steps, dtype=np.int64), kk, sensing_range is not None,
                                  float(sensing_range or 0.0) ** 2, float(dropout), col, out)


# ---------------------------------------------------------------------- terms and flags


def _combine(block: Any, w: Any, out: Any) -> None:  # pragma: no cover
    """sum_k w_k block_k, in order (as rewards.combine)."""
    nb, n = out.shape
    for b in _numba.prange(nb):
        for i in range(n):
            t = w[0] * block[0, b, i]
            for k in range(1, w.size):
                t += w[k] * block[k, b, i]
            out[b, i] = t


def _done(phase: Any, done: int, toppled: Any, oob: Any, topple_ends: bool, boundary_ends: bool,
          steps: Any, max_cycles: int, term: Any, trunc: Any) -> None:  # pragma: no cover
    nb, n = term.shape
    for b in _numba.prange(nb):
        over = steps[b] >= max_cycles
        for i in range(n):
            t = phase[b] == done
            if topple_ends and toppled[b, i]:
                t = True
            if boundary_ends and oob[b, i]:
                t = True
            term[b, i] = t
            trunc[b, i] = over and not t


_COMBINE, _DONE = _twin(_combine), _twin(_done)
_ONE = np.array([1.0, 0.0], dtype=np.float32)

# The term kernel is written from the registry: one row per term with a compiled form
# (``rewards.COMPILED_FORMS``), each row that term's function of one robot, so the
# kernel is the terms' own definitions inlined, whatever terms an env computes.
_TERM_SOURCE = """
def terms_kernel(slot_d, pot0, pot1, pot_start, theta, margin, top_before, topple_ends, phase1, phase0, done,
                 collision, effort, z0, z1, alive, one, block):
    nb, n = theta.shape
    for b in prange(nb):
        completed = phase1[b] == done and phase0[b] != done
        acc = 0.0
        for i in range(1, n):
            acc += slot_d[b, i]
        team = slot_d.dtype.type(acc / max(n - 1, 1))
        for i in range(n):
            al = one[0] if alive[b, i] else one[1]
            sd, p0, p1, ps = slot_d[b, i], pot0[b, i], pot1[b, i], pot_start[b, i]
            th, mg, tb, co, ef = theta[b, i], margin[b, i], top_before[b, i], collision[b, i], effort[b, i]
            za, zb = z0[b, i], z1[b, i]
{rows}
"""
_TERM_KERNELS: dict[tuple[Any, ...], tuple[Any, Any]] = {}


def _importable(form: Any) -> bool:
    """Whether a compiled form can be imported by name from its module (not __main__)."""
    mod = sys.modules.get(getattr(form.py_func, "__module__", "") or "")
    return (mod is not None and mod.__name__ != "__main__" and getattr(mod, form.py_func.__name__, None) is form
            and getattr(mod, "__file__", None) is not None)


def _cache_dir() -> str | None:
    """Where generated term kernels are written, so that numba caches their machine code on
    disk: ``$UNDULATING_MARL_CACHE`` or ``$XDG_CACHE_HOME/undulating_marl`` (``~/.cache``);
    None where it is not writable (then each process compiles its own)."""
    root = os.environ.get("UNDULATING_MARL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "undulating_marl")
    path = os.path.join(root, "term_kernels")
    try:
        os.makedirs(path, exist_ok=True)
        return path if os.access(path, os.W_OK) else None
    except OSError:
        return None


def _term_kernel(names: tuple[str, ...], forms: tuple[Any, ...], rows: tuple[int, ...]) -> tuple[Any, Any]:
    """(serial, parallel) builds of the kernel of ``forms`` into block rows ``rows``, made
    once per process and set of forms. Where every form is importable (the built-in
    terms, a user term defined in a module), the kernel is written to a file named by
    the hash of its source and its forms' sources, so that its compiled code is cached on
    disk like the package's own kernels; otherwise it is compiled in the process (a few
    seconds, once)."""
    key = (names, forms, rows)
    got = _TERM_KERNELS.get(key)
    if got is not None:
        return got
    body = _TERM_SOURCE.replace("{rows}", "\n".join(
        f"            block[{r}, b, i] = f{k}(sd, team, i == 0, p0, p1, ps, th, mg, tb, topple_ends, "
        f"completed, co, ef, za, zb) * al" for k, r in enumerate(rows)))
    where = _cache_dir() if all(_importable(f) for f in forms) else None
    if where is not None:
        header = "".join(f"from {f.py_func.__module__} import {f.py_func.__name__} as f{k}\n"
                         for k, f in enumerate(forms))
        src = ('"""Generated by undulating_marl.core._step_kernels: the reward-term kernel of '
               f'{", ".join(names)}."""\n'
               "from numba import prange\n\nfrom undulating_marl.core._kernels import _jit, _jit_parallel\n"
               + header + body + "\n\nserial = _jit(terms_kernel)\nparallel = _jit_parallel(terms_kernel)\n")
        digest = hashlib.sha1("\0".join([src, _version()] + [inspect.getsource(f.py_func) for f in forms])
                              .encode()).hexdigest()[:16]
        path = os.path.join(where, f"terms_{digest}.py")
        if not os.path.exists(path):
            tmp = f"{path}.{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(src)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(f"_undulating_marl_terms_{digest}", path)
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        sys.modules[spec.name] = module  # type: ignore[union-attr]  # numba's disk cache imports it by name
        spec.loader.exec_module(module)  # type: ignore[union-attr]
        got = (module.serial, module.parallel)
    else:
        scope: dict[str, Any] = {"prange": _numba.prange, **{f"f{k}": f for k, f in enumerate(forms)}}
        exec(compile(body, f"<reward terms {', '.join(names)}>", "exec"), scope)
        opts = {"cache": False, "nogil": True, "fastmath": False, "error_model": "numpy"}
        fn = scope["terms_kernel"]
        got = (_numba.njit(**opts)(fn), _numba.njit(parallel=True, **opts)(fn))
    _TERM_KERNELS[key] = got
    return got


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("undulating_marl")
    except Exception:
        return "unknown"


def reward_terms(names: tuple[str, ...], rows: tuple[int, ...], slot_distance: np.ndarray, pot0: np.ndarray,
                 pot1: np.ndarray, pot_start: np.ndarray, pose: Any, top_before: np.ndarray, topple_ends: bool,
                 phase1: np.ndarray, phase0: np.ndarray, done: int, collision: np.ndarray, effort: np.ndarray,
                 z0: np.ndarray, z1: np.ndarray, alive: np.ndarray, out: np.ndarray) -> None:
    """The terms ``names`` (each with a compiled form in ``rewards.COMPILED_FORMS``) of
    one step, times the alive mask, into rows ``rows`` of ``out`` (terms, B, n) float32."""
    from undulating_marl.core.rewards import COMPILED_FORMS

    pair = _term_kernel(names, tuple(COMPILED_FORMS[k] for k in names), rows)
    _pick(pair, alive.shape[0])(slot_distance, pot0, pot1, pot_start, pose.theta, pose.margin, top_before,
                                topple_ends, phase1, phase0, done, collision,
                                effort if effort.shape == alive.shape else np.broadcast_to(effort, alive.shape),
                                z0, z1, alive, _ONE, out)


def combine(block: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted sum of the term block (weights float32, in the block's order)."""
    out = np.empty(block.shape[1:], dtype=np.float32)
    _pick(_COMBINE, out.shape[0])(block, weights, out)
    return out


def done_flags(phase: np.ndarray, done: int, toppled: np.ndarray, oob: np.ndarray, topple_ends: bool,
               boundary_ends: bool, steps: np.ndarray, max_cycles: int) -> tuple[np.ndarray, np.ndarray]:
    term = np.empty(toppled.shape, dtype=bool)
    trunc = np.empty(toppled.shape, dtype=bool)
    _pick(_DONE, term.shape[0])(phase, done, toppled, oob, topple_ends, boundary_ends, steps, max_cycles, term,
                                trunc)
    return term, trunc
