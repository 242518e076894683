"""Compiled kernels for the sequential parts of the core: the eq. (4) swap pass and the
k-nearest-neighbour search.

The eq. (4) pass is sequential (each swap changes the later comparisons) and the
neighbour search would build all n^2 distances and sort many short rows in numpy; here
both are compiled loops, the neighbour search through a cell grid for more than 32
robots (about O(n k) instead of O(n^2)). The collision term and Q(k) come from each
robot's nearest neighbour. The robot step, its pose, the hills terrain, the
observations and the reward terms are compiled in :mod:`undulating_marl.core._step_kernels`.

**One route.** Since 0.3.0 numba is a required dependency and these kernels are the
only runtime route; importing the package without numba raises ``ImportError`` saying
so. Until 0.2.0 every stage also had a numpy route for machines without numba. Why one
route, and this one, by measurement (Intel Xeon, 2 cores, 2026-12-14, median of 5): the
numpy routes stepped one env of 10 robots at 1,680 env-steps/s against 5,709 compiled
(0.29x) and B=1024 at 1.29 M robot-steps/s against 1.98 M (0.65x; 0.95x VMAS against
2.0x in ``benchmarks/RESULTS.md``), so nobody who cares about speed ran them, while
every change to the core had to be written twice and kept bit-identical. They live on, unchanged, as the
readable reference in ``tests/reference/numpy_routes.py``.

**The reference's numbers:** the eq. (4) pass and the neighbour search do the same
operations as the reference in the same order (numba compiles without fast-math: no
reassociation, no fused multiply-add), and ``tests/core/test_kernels.py`` compares them
with it exactly on random cases (ties, duplicates, lines of robots); whole rollouts,
whose step uses :mod:`undulating_marl.core._fastmath` since ``formation_v3``, agree to
rounding. Among neighbours at exactly the same distance both list the lower index first.
Every kernel compiles with numpy's error model (a float division by zero gives inf or
NaN instead of raising), which lets loops vectorise.

Compiled code is cached on disk next to this file, so only the first import on a
machine pays the compile time (about 2 s).
"""

from __future__ import annotations

import os
import threading
import types
from typing import Any

import numpy as np

__all__ = ["swap_pass", "swap_pass_near", "nearest_from_positions"]

#: Robots per chunk of the fused kernels: each chunk's stages run as loops over its robots
#: (which vectorise), on scratch rows that stay in cache.
CHUNK = 256


def _load() -> Any:
    try:
        import numba
    except Exception as exc:  # not installed, or built against another numpy
        raise ImportError(
            "undulating_marl needs numba (a required dependency since 0.3.0): its core step runs as "
            f"compiled kernels. Install it with `pip install 'numba>=0.59'` ({type(exc).__name__}: {exc})"
        ) from exc
    return numba


_numba = _load()

#: The package's files with compiled code, each calling into the others. numba's disk
#: cache checks only the file of the function it caches, so a kernel that inlines a
#: formula of another file would keep running the old formula after that file changed
#: (an edit, a ``git pull`` into an editable install). :func:`_drop_stale_cache` clears
#: the package's cached kernels whenever any of these files differs from the last run.
_COMPILED_FILES = ("core/_fastmath.py", "core/_formulas.py", "core/_guidance_kernels.py", "core/_kernels.py",
                   "core/_robot_kernels.py", "core/_step_kernels.py", "core/_task_kernels.py",
                   "core/_terrain_kernels.py", "core/motion/dynamic.py", "core/motion/kinematic.py", "core/rewards.py",
                   "policies/safe.py")


def _drop_stale_cache(pkg: str | None = None) -> None:
    """Remove the cached kernels (``*.nbi``, ``*.nbc`` in the package's ``__pycache__``)
    when the compiled files' contents differ from the stamp of the last run; ``pkg`` is
    the package folder (``undulating_marl/``)."""
    import glob
    import hashlib

    pkg = pkg or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    digest = hashlib.sha1()
    for rel in _COMPILED_FILES:
        try:
            with open(os.path.join(pkg, rel), "rb") as f:
                digest.update(rel.encode() + b"\0" + f.read())
        except OSError:
            return  # not a source tree we can read: leave numba's cache as it is
    stamp = os.path.join(pkg, "core", "__pycache__", "compiled_sources.sha1")
    try:
        with open(stamp) as f:
            if f.read().strip() == digest.hexdigest():
                return
    except OSError:
        pass
    try:
        for folder in ("core", "core/motion", "policies"):
            for path in glob.glob(os.path.join(pkg, folder, "__pycache__", "*.nb[ci]")):
                try:
                    os.remove(path)
                except OSError:
                    pass  # another process removed it first
        os.makedirs(os.path.dirname(stamp), exist_ok=True)
        tmp = f"{stamp}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(digest.hexdigest())
        os.replace(tmp, stamp)
    except OSError:
        pass  # a read-only install: numba keeps its cache elsewhere, rebuilt with the package


_drop_stale_cache()

#: From this many environments on, the per-environment kernels (neighbour search, eq. (4)
#: pass) run in parallel over environments (numba ``prange``). Environments are
#: independent, so the numbers are the same; below it, threads cost more than they save.
#: Only the main thread launches parallel kernels: the workqueue threading layer must not
#: be entered by two threads at once, so envs stepped from other threads use the serial
#: kernels.
PARALLEL_MIN_BATCH = 64

#: Up to this many robots per environment the neighbour search takes all pairs
#: (``_knn_small``); above, a cell grid (``_knn_env``).
SMALL_TEAM = 32


#: In a forked child, whether it must run the serial kernels: None until the first batch
#: large enough for the parallel ones asks (:func:`_fork_serial`). GNU OpenMP (libgomp) is
#: not fork safe: a forked child that enters a parallel region of a libgomp whose threads
#: the parent had started is terminated ("fork() called from a process already using GNU
#: OpenMP") or hangs, so a ``multiprocessing`` fork pool, SB3's ``SubprocVecEnv`` with fork
#: or a DataLoader worker would die or wait for ever. numba picks its ``omp`` layer on
#: Linux wherever libgomp is present, and torch ships a libgomp of the same soname, so the
#: parent may have started libgomp's threads through numba or through torch. Such a child
#: runs the serial kernels instead: the same numbers, on one core (the right share when
#: several workers run). A child keeps the parallel kernels when its parent ran numba's
#: fork-safe ``workqueue`` or ``tbb`` layer, or ran no parallel kernel and has no libgomp
#: loaded; spawn and forkserver children start clean. The layer itself is left as numba
#: chose it (or as ``NUMBA_THREADING_LAYER`` says): workqueue stepped B = 64 / 1024 / 8192
#: at 0.26x / 0.52x / 0.82x of omp's speed, and a forked child on the serial kernels at
#: 0.88x at B = 1024 (``benchmarks/bench_threading.py``, 2-core Intel Xeon, one run), so
#: forcing a fork-safe layer would slow every parent more than the serial kernels slow a
#: child. A process that imports this package only after it was forked is not covered:
#: import it before forking.
_SERIAL_AFTER_FORK: bool | None = False


def _after_fork_in_child() -> None:
    global _SERIAL_AFTER_FORK
    if _SERIAL_AFTER_FORK is not True:
        _SERIAL_AFTER_FORK = None  # decided on first use: the parent's state is this process's now


def _libgomp_loaded() -> bool:
    """Whether a GNU OpenMP runtime is mapped into this process (numba's or torch's)."""
    try:
        with open("/proc/self/maps") as f:
            return any("libgomp" in line for line in f)
    except OSError:  # no /proc: assume the worst
        return True


def _fork_serial() -> bool:
    """Decide, once per forked child, whether it runs the serial kernels (see above)."""
    global _SERIAL_AFTER_FORK
    try:
        layer: str | None = _numba.threading_layer()
    except ValueError:  # numba ran no parallel kernel in the parent
        layer = None
    if layer == "omp":
        serial = True
    elif layer is not None:  # workqueue or tbb: fork safe
        serial = False
    else:  # the child would launch numba's layer now: omp, unless the user chose otherwise
        chosen = str(_numba.config.THREADING_LAYER).lower()
        serial = chosen not in ("workqueue", "tbb", "safe", "forksafe") and _libgomp_loaded()
    _SERIAL_AFTER_FORK = serial
    return serial


if hasattr(os, "register_at_fork"):  # POSIX
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _parallel(batch: int) -> bool:
    if batch < PARALLEL_MIN_BATCH or threading.current_thread() is not threading.main_thread():
        return False
    serial = _SERIAL_AFTER_FORK
    if serial is None:
        serial = _fork_serial()
    return not serial


def _jit(func: Any) -> Any:
    """Compile lazily, cached on disk where numba finds a writable place for it."""
    try:
        return _numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")(func)
    except Exception:  # no writable cache location: compile per process instead
        return _numba.njit(cache=False, nogil=True, fastmath=False, error_model="numpy")(func)

def _jit_parallel(func: Any) -> Any:
    """The same function compiled with ``parallel=True``, for large batches.

    It is compiled from a twin of ``func`` named ``<name>_parallel``: numba keys its disk
    cache by the function's qualified name, line and signature but not by ``parallel``,
    so the two builds of one function would share cache entries, and a process that
    found the parallel build cached would run it from the serial dispatcher too (threads
    at batch 1, in other threads than the main one, and oversubscribed cores when
    several processes run)."""
    twin = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_parallel", func.__defaults__,
                              func.__closure__)
    twin.__qualname__ = func.__qualname__ + "_parallel"
    twin.__module__ = func.__module__
    twin.__doc__ = func.__doc__
    try:
        return _numba.njit(cache=True, nogil=True, fastmath=False, parallel=True, error_model="numpy")(twin)
    except Exception:
        return _numba.njit(cache=False, nogil=True, fastmath=False, parallel=True, error_model="numpy")(twin)

def _twin(func: Any) -> tuple[Any, Any]:
    """(serial, parallel) builds of a kernel whose outer loop is ``prange`` over
    environments (``prange`` runs as ``range`` in the serial one)."""
    return _jit(func), _jit_parallel(func)


def _pick(pair: tuple[Any, Any], batch: int) -> Any:
    """The build of ``pair`` for a batch of ``batch`` environments (:func:`_parallel`)."""
    return pair[1] if _parallel(batch) else pair[0]


@_jit
def _swap_env(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, d: np.ndarray) -> None:  # pragma: no cover
    """Eq. (4) over all follower pairs of one environment, in place; ``d`` (n, n) scratch."""
    n = asg.shape[0]
    for i in range(n):
        for s in range(n):
            dx = pos[i, 0] - slots[s, 0]
            dy = pos[i, 1] - slots[s, 1]
            d[i, s] = np.sqrt(dx * dx + dy * dy)
    for i in range(1, n):
        for j in range(i + 1, n):
            ai = asg[i]
            aj = asg[j]
            if d[i, aj] + d[j, ai] < d[i, ai] + d[j, aj]:
                asg[i] = aj
                asg[j] = ai

@_jit
def _swap_pass(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray) -> None:  # pragma: no cover
    bsz, n = asg.shape
    d = np.empty((n, n), dtype=np.float64)
    for b in range(bsz):
        _swap_env(pos[b], slots[b], asg[b], d)

@_jit_parallel
def _swap_pass_par(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray) -> None:  # pragma: no cover
    bsz, n = asg.shape
    for b in _numba.prange(bsz):  # environments are independent: the same numbers as the serial pass
        _swap_env(pos[b], slots[b], asg[b], np.empty((n, n), dtype=np.float64))

@_jit
def _swap_pair(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, i: int, j: int) -> None:  # pragma: no cover
    """Eq. (4) for one pair of one environment, in place (float64, as in formation.py)."""
    x = asg[i]
    y = asg[j]
    xi, yi = pos[i, 0], pos[i, 1]
    xj, yj = pos[j, 0], pos[j, 1]
    ux, uy = slots[x, 0], slots[x, 1]
    vx, vy = slots[y, 0], slots[y, 1]
    if (np.sqrt((xi - vx) * (xi - vx) + (yi - vy) * (yi - vy))
            + np.sqrt((xj - ux) * (xj - ux) + (yj - uy) * (yj - uy))
            < np.sqrt((xi - ux) * (xi - ux) + (yi - uy) * (yi - uy))
            + np.sqrt((xj - vx) * (xj - vx) + (yj - vy) * (yj - vy))):
        asg[i] = y
        asg[j] = x

@_jit
def _swap_pass_codes(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, codes: np.ndarray,
                     n: int) -> None:  # pragma: no cover
    for b in range(codes.shape[0]):
        prev = -1
        for p in range(codes.shape[1]):
            c = codes[b, p]
            if c == prev:  # sorted codes i * n + j: each pair once, in order
                continue
            prev = c
            i = c // n
            if i >= 1:  # the leader keeps slot 0
                _swap_pair(pos[b], slots[b], asg[b], i, c % n)

@_jit
def _before(v: Any, j: int, w: Any, i: int) -> bool:  # pragma: no cover
    """(v, j) < (w, i): by distance, then by index (a stable sort's order)."""
    return v < w or (v == w and j < i)

@_jit
def _emit(pos: np.ndarray, i: int, k: int, best: np.ndarray, bi: np.ndarray, order: np.ndarray,
          rx: np.ndarray, ry: np.ndarray, dk: np.ndarray) -> None:  # pragma: no cover
    """Write robot i's k nearest (indices ``bi``, squared distances ``best``) and their offsets."""
    xi, yi = pos[i, 0], pos[i, 1]
    for q in range(k):
        j = bi[q]
        order[i, q] = j
        rx[i, q] = pos[j, 0] - xi
        ry[i, q] = pos[j, 1] - yi
        dk[i, q] = best[q]

@_jit
def _knn_small(pos: np.ndarray, k: int, order: np.ndarray, rx: np.ndarray, ry: np.ndarray, dk: np.ndarray,
               best: np.ndarray, bi: np.ndarray) -> None:  # pragma: no cover
    """All pairs of one environment of at most 32 robots, every robot's k best kept at
    once: ``best``/``bi`` (k, n) scratch, both in the dtype of ``pos`` (indices are small
    whole numbers, exact in float32), so that the loop over robots runs as one vector.

    Candidates arrive in index order; each enters the sorted list of robot i by a chain
    of compare-and-swaps with no branch: it goes in front of the first entry it is
    strictly nearer than, and every entry after that moves down one place (the entry it
    displaces precedes the ones after it). So among equal distances the lower index comes
    first, as in the insertion search."""
    n = pos.shape[0]
    inf = pos.dtype.type(np.inf)
    for q in range(k):
        for i in range(n):
            best[q, i] = inf
            bi[q, i] = n
    for j in range(n):
        xj, yj = pos[j, 0], pos[j, 1]
        for i in range(n):
            ddx = xj - pos[i, 0]
            ddy = yj - pos[i, 1]
            x = ddx * ddx + ddy * ddy
            x = inf if j == i else x
            c = pos.dtype.type(j)
            moving = False
            for q in range(k):
                bq = best[q, i]
                cq = bi[q, i]
                moving = moving | (x < bq)
                best[q, i] = x if moving else bq
                bi[q, i] = c if moving else cq
                x = bq if moving else x
                c = cq if moving else c
    for i in range(n):
        xi, yi = pos[i, 0], pos[i, 1]
        for q in range(k):
            j = int(bi[q, i])
            order[i, q] = j
            rx[i, q] = pos[j, 0] - xi
            ry[i, q] = pos[j, 1] - yi
            dk[i, q] = best[q, i]

@_jit
def _knn_env(pos: np.ndarray, k: int, order: np.ndarray, rx: np.ndarray, ry: np.ndarray, dk: np.ndarray,
             best: np.ndarray, bi: np.ndarray, cell: np.ndarray, items: np.ndarray) -> None:  # pragma: no cover
    """One environment's k nearest through a cell grid (``pos`` (n, 2), outputs (n, k));
    the last four arrays are scratch: ``best``/``bi`` (k,), ``cell``/``items`` (n,)."""
    n = pos.shape[0]
    x0, x1 = np.float64(pos[0, 0]), np.float64(pos[0, 0])
    y0, y1 = np.float64(pos[0, 1]), np.float64(pos[0, 1])
    for i in range(1, n):
        x0 = min(x0, np.float64(pos[i, 0]))
        x1 = max(x1, np.float64(pos[i, 0]))
        y0 = min(y0, np.float64(pos[i, 1]))
        y1 = max(y1, np.float64(pos[i, 1]))
    # square cells of side s, about one robot per cell over the bounding box
    # (a long thin box gets cells of its length / n: still about one robot each)
    s = max(np.sqrt((x1 - x0) * (y1 - y0) / n), max(x1 - x0, y1 - y0) / n, 1e-9)
    gx = min(int((x1 - x0) / s) + 1, 4096)
    gy = min(int((y1 - y0) / s) + 1, 4096)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for i in range(n):
        cx = min(int((np.float64(pos[i, 0]) - x0) / s), gx - 1)
        cy = min(int((np.float64(pos[i, 1]) - y0) / s), gy - 1)
        cell[i] = cy * gx + cx
        start[cell[i] + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    for i in range(n):
        items[fill[cell[i]]] = i
        fill[cell[i]] += 1
    for i in range(n):
        xi, yi = pos[i, 0], pos[i, 1]
        cxi, cyi = cell[i] % gx, cell[i] // gx
        m = 0
        r = 0
        while True:
            for cy in range(max(cyi - r, 0), min(cyi + r, gy - 1) + 1):
                # a ring's top and bottom rows whole, its inner rows' two end cells
                if cy == cyi - r or cy == cyi + r:
                    lo, hi, step = max(cxi - r, 0), min(cxi + r, gx - 1), 1
                else:
                    lo, hi, step = cxi - r, cxi + r, 2 * r
                for cx in range(lo, hi + 1, step):
                    if cx < 0 or cx >= gx:
                        continue
                    c = cy * gx + cx
                    for t in range(start[c], start[c + 1]):
                        j = items[t]
                        if j == i:
                            continue
                        ddx = pos[j, 0] - xi
                        ddy = pos[j, 1] - yi
                        v = ddx * ddx + ddy * ddy
                        if m == k:
                            if not _before(v, j, best[k - 1], bi[k - 1]):
                                continue
                            q = k - 1
                        else:
                            q = m
                            m += 1
                        while q > 0 and _before(v, j, best[q - 1], bi[q - 1]):
                            best[q] = best[q - 1]
                            bi[q] = bi[q - 1]
                            q -= 1
                        best[q] = v
                        bi[q] = j
            if r >= max(cxi, gx - 1 - cxi, cyi, gy - 1 - cyi):
                break  # every cell scanned
            # Robots outside rings 0..r are at least r * s away; stop when the k-th
            # best is clearly nearer (the margin covers rounding of cells and d2).
            if m == k and np.float64(best[k - 1]) < (r * s) * (r * s) * (1.0 - 1e-4):
                break
            r += 1
        _emit(pos, i, k, best, bi, order, rx, ry, dk)

@_jit
def _knn_grid(pos: np.ndarray, k: int, order: np.ndarray, rx: np.ndarray, ry: np.ndarray,
              dk: np.ndarray) -> None:  # pragma: no cover
    bsz, n, _ = pos.shape
    if n <= SMALL_TEAM:
        sb = np.empty((k, n), dtype=pos.dtype)
        sbi = np.empty((k, n), dtype=pos.dtype)
        for b in range(bsz):
            _knn_small(pos[b], k, order[b], rx[b], ry[b], dk[b], sb, sbi)
        return
    best = np.empty(k, dtype=pos.dtype)  # the k best so far, ascending, and their indices
    bi = np.empty(k, dtype=np.int64)
    cell = np.empty(n, dtype=np.int64)
    items = np.empty(n, dtype=np.int64)
    for b in range(bsz):
        _knn_env(pos[b], k, order[b], rx[b], ry[b], dk[b], best, bi, cell, items)

@_jit_parallel
def _knn_grid_par(pos: np.ndarray, k: int, order: np.ndarray, rx: np.ndarray, ry: np.ndarray,
                  dk: np.ndarray) -> None:  # pragma: no cover
    bsz, n, _ = pos.shape
    per = 32  # environments per task: scratch allocated once per task, not per environment
    for c in _numba.prange((bsz + per - 1) // per):  # environments are independent: the serial search's numbers
        if n <= SMALL_TEAM:
            sb = np.empty((k, n), dtype=pos.dtype)
            sbi = np.empty((k, n), dtype=pos.dtype)
            for b in range(c * per, min(bsz, (c + 1) * per)):
                _knn_small(pos[b], k, order[b], rx[b], ry[b], dk[b], sb, sbi)
            continue
        best = np.empty(k, dtype=pos.dtype)
        bi = np.empty(k, dtype=np.int64)
        cell = np.empty(n, dtype=np.int64)
        items = np.empty(n, dtype=np.int64)
        for b in range(c * per, min(bsz, (c + 1) * per)):
            _knn_env(pos[b], k, order[b], rx[b], ry[b], dk[b], best, bi, cell, items)


def nearest_from_positions(pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each robot's k nearest others from positions (B, n, 2): all pairs for n <= 32,
    through a cell grid above (about O(n k) per environment instead of O(n^2)). Returns ``order`` (B, n, k) intp,
    nearest first, ties by lower index, and the neighbours' ``x_j - x_i``, ``y_j - y_i``
    and squared distance, each (B, n, k) in the dtype of ``pos``, computed exactly as
    the all-pairs route computes them. Needs 1 <= k <= n - 1."""
    pos = np.ascontiguousarray(pos)
    shape = pos.shape[:2] + (k,)
    order = np.empty(shape, dtype=np.intp)
    rx, ry, dk = (np.empty(shape, dtype=pos.dtype) for _ in range(3))
    (_knn_grid_par if _parallel(pos.shape[0]) else _knn_grid)(pos, k, order, rx, ry, dk)
    return order, rx, ry, dk


def swap_pass(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray) -> None:
    """The eq. (4) pass over all follower pairs, in place on ``asg`` (B, n) intp, with
    distances from ``pos`` and ``slots`` (B, n, 2) float64."""
    run = _swap_pass_par if _parallel(asg.shape[0]) else _swap_pass
    run(np.ascontiguousarray(pos, dtype=np.float64), np.ascontiguousarray(slots, dtype=np.float64), asg)


def swap_pass_near(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, k: int) -> None:
    """The eq. (4) pass over the pairs (i, j), i < j, where j is among i's k nearest or i
    among j's (see ``formation.allocate_pairwise_swap``), for all environments at once, in
    place on ``asg`` (B, n) intp; ``pos``, ``slots`` (B, n, 2) float64. Needs
    1 <= k <= n - 1."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    slots = np.ascontiguousarray(slots, dtype=np.float64)
    order = nearest_from_positions(pos, k)[0]
    bsz, n, _ = order.shape
    me = np.arange(n)[:, None]
    codes = np.sort((np.minimum(me, order) * n + np.maximum(me, order)).reshape(bsz, -1), axis=1)
    _swap_pass_codes(pos, slots, asg, codes, n)
