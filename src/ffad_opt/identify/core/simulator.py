"""Whole-record simulator: :func:`build_simulator` and :class:`Simulator`.

The per-sample function of :func:`~.sensitivity.sample_functions` runs under
``Function.mapaccum`` over chunks of at most :data:`CHUNK_SAMPLES` samples (one CasADi call
per chunk, the state and sensitivities carried from chunk to chunk), evaluated into
preallocated numpy buffers, optionally compiled to C (:func:`~.native.compile_native`, cached,
with a fallback to CasADi's virtual machine when no compiler works; the compiled drivers take
the record length as an argument and need no CasADi record function at all).  A ``mapaccum``
over a whole long record costs time and memory faster than linear in its length to build
(FFAD, 12 sensitivity columns: 150 s and 7 GB for 100 000 samples), chunks keep both linear.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError

from .model import OutputErrorModel
from .native import NativeRecord, compile_native
from .sensitivity import SampleFunctions, sample_functions, wrt_indices

__all__ = ["Simulator", "build_simulator", "call_buffered", "as_f64", "ROW_KERNEL_MIN_COLUMNS", "CHUNK_SAMPLES"]

#: samples per ``mapaccum`` call of the uncompiled evaluators (records up to this length are
#: one call, as before)
CHUNK_SAMPLES = 2000

#: fewest sensitivity columns for which the compiled "staged" recursion uses the row-major
#: driver :func:`staged_source` (FFAD, 60 s at 50 Hz, 12 columns: 38 ms per sensitivity run
#: instead of 50 ms; 5 columns: 17.0 ms against 16.6 ms for the SX loop, so not there)
ROW_KERNEL_MIN_COLUMNS = 8


def _record_functions(model: OutputErrorModel, sf: SampleFunctions, n: int, m: int):
    """Chunk MX functions over ``n`` samples: ``simulate(x0, U, Ub, p) -> (x_n, Y)`` and
    ``sensitivities(x0, S0, U, Ub, p) -> (x_n, S_n, Y, dYT)``, one ``mapaccum`` each.

    ``Ub`` are the inputs one sample on (``u_{k+1}``; the record's last input repeated after
    its end: one unused step), so the per-sample outputs are the record outputs and the state
    (and sensitivities) after the chunk start the next chunk.
    """
    nx, nu, npar = model.nx, model.nu, model.np
    x0 = ca.MX.sym("x0", nx)
    U = ca.MX.sym("U", nu, n)
    Ub = ca.MX.sym("Ub", nu, n)
    p = ca.MX.sym("p", npar)
    P = ca.repmat(p, 1, n)
    X, Y = sf.step.mapaccum("sim_acc", n)(x0, U, Ub, P)
    sim_fn = ca.Function("simulate", [x0, U, Ub, p], [X[:, n - 1], Y], ["x0", "U", "Ub", "p"], ["x_end", "Y"])
    S0 = ca.MX.sym("S0", nx, m)
    X, S, Ys, dYT = sf.sens.mapaccum("sens_acc", n, 2)(x0, S0, U, Ub, P)
    sens_fn = ca.Function("sensitivities", [x0, S0, U, Ub, p], [X[:, n - 1], S[:, (n - 1) * m:], Ys, dYT],
                          ["x0", "S0", "U", "Ub", "p"], ["x_end", "S_end", "Y", "dYT"])
    return sim_fn, sens_fn


def _bind(cache: dict, fn: ca.Function):
    """The (reused) ``FunctionBuffer`` of ``fn`` and its input sizes: creating a buffer costs
    ~70 us, as much as evaluating a short record."""
    key = id(fn)
    got = cache.get(key)
    if got is None or got[0] is not fn:
        buf, evaluate = fn.buffer()
        got = cache[key] = (fn, buf, evaluate, tuple(fn.nnz_in(i) for i in range(fn.n_in())))
    return got[1], got[2], got[3]


def call_buffered(fn: ca.Function, args, results, cache: dict | None = None) -> None:
    """Evaluate ``fn`` reading ``args`` and writing ``results`` in place (numpy buffers)."""
    buf, evaluate, sizes = _bind({} if cache is None else cache, fn)
    for i, a in enumerate(args):
        if a.size != sizes[i]:
            raise InputError(f"{fn.name()}: input {fn.name_in(i)} has {a.size} entries, "
                             f"expected {sizes[i]}")
        buf.set_arg(i, memoryview(a))
    for i, r in enumerate(results):
        buf.set_res(i, memoryview(r))
    evaluate()


def as_f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


@dataclass(frozen=True)
class Simulator:
    """Whole-record evaluators for one model, step, record length and sensitivity set.

    * ``simulate(x0, U, p) -> Y``  with ``U`` of shape ``(N, nu)`` and ``Y`` ``(N, ny)``
    * ``sensitivities(x0, S0, U, p) -> (Y, dY)`` with ``S0`` ``(nx, m)``, ``dY`` ``(N, ny, m)``
      (C-contiguous: CasADi writes it in that layout, see :class:`SampleFunctions`)

    Built by :func:`build_simulator`; immutable apart from the reused CasADi evaluation
    buffers (so one simulator must not be evaluated from two threads at once).
    """

    model: OutputErrorModel
    dt: float
    n: int
    wrt: tuple[str, ...]
    n_extra: int
    sim_fn: ca.Function | None        # mapaccum mode, uncompiled: chunk functions (see
    sens_fn: ca.Function | None       # _record_functions), None when compiled; loop mode: sf
    mode: str
    substeps: int = 1
    method: str = "jacobian"
    compiled: bool = False
    notes: tuple[str, ...] = ()
    native: NativeRecord | None = None
    sample_fns: SampleFunctions | None = None   # builds the chunk functions of other lengths
    _buffers: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def m(self) -> int:
        return len(self.wrt) + self.n_extra

    def _chunks(self):
        """``(a, b, sim_fn, sens_fn)`` per chunk of the record (mapaccum mode, uncompiled)."""
        c = int(self.sim_fn.size2_in(1))   # the chunk length of the prebuilt functions
        for a in range(0, self.n, c):
            b = min(a + c, self.n)
            if b - a == c:
                yield a, b, self.sim_fn, self.sens_fn
            else:
                key = ("chunk", b - a)
                if key not in self._buffers:
                    self._buffers[key] = _record_functions(self.model, self.sample_fns, b - a, self.m)
                yield a, b, *self._buffers[key]

    def _ub(self, U, a, b):
        """Inputs one sample on for samples ``a..b-1`` (the last input repeated at the end)."""
        if b < self.n:
            return U[a + 1:b + 1]
        return np.ascontiguousarray(np.vstack([U[a + 1:b], U[-1:]]))

    def simulate(self, x0, U, p) -> np.ndarray:
        U = as_f64(U)
        if self.mode == "loop":
            return self._loop_sim(x0, U, p)
        Y = np.empty((self.n, self.model.ny))
        p = as_f64(p).ravel()
        if self.native is not None:
            self.native.simulate(self.n, as_f64(x0).ravel(), U, p, Y)
            return Y
        x = as_f64(x0).ravel().copy()
        for a, b, sim_fn, _ in self._chunks():
            x_end = np.empty_like(x)
            call_buffered(sim_fn, (x, U[a:b], self._ub(U, a, b), p), (x_end, Y[a:b]), self._buffers)
            x = x_end
        return Y

    def sensitivities(self, x0, S0, U, p) -> tuple[np.ndarray, np.ndarray]:
        U = as_f64(U)
        if self.mode == "loop":
            return self._loop_sens(x0, S0, U, p)
        Y = np.empty((self.n, self.model.ny))
        dY = np.empty((self.n, self.model.ny, self.m))
        # CasADi is column-major: an (N, nu) C array is the nu x N input, S0 (nx, m) goes
        # in transposed, Y (ny x N) is (N, ny) and dY^T (m x ny*N) is (N, ny, m).
        S0 = np.asarray(S0, dtype=float)
        if self.native is not None and self.native.rows:
            self.native.sensitivities(self.n, as_f64(x0).ravel(), as_f64(S0).ravel(), U, as_f64(p).ravel(), Y, dY)
            return Y, dY
        x, S, p = as_f64(x0).ravel().copy(), as_f64(S0.T).ravel(), as_f64(p).ravel()
        if self.native is not None:
            self.native.sensitivities(self.n, x, S, U, p, Y, dY)
            return Y, dY
        for a, b, _, sens_fn in self._chunks():
            x_end, S_end = np.empty_like(x), np.empty_like(S)
            call_buffered(sens_fn, (x, S, U[a:b], self._ub(U, a, b), p), (x_end, S_end, Y[a:b], dY[a:b]), self._buffers)
            x, S = x_end, S_end
        return Y, dY

    # python-loop variant (kept for the timing comparison in docs) ---------------------------
    # The per-sample Function is evaluated through a CasADi FunctionBuffer that reads and
    # writes rows of preallocated numpy arrays.
    def _loop_sim(self, x0, U, p):
        sf = self.sim_fn
        nx, ny = self.model.nx, self.model.ny
        X = np.empty((self.n, nx))
        Y = np.empty((self.n, ny))
        X[0] = np.asarray(x0, float).ravel()
        p = as_f64(p)
        buf, evaluate, _ = _bind(self._buffers, sf.step)
        buf.set_arg(3, memoryview(p))
        for k in range(self.n - 1):
            buf.set_arg(0, memoryview(X[k]))
            buf.set_arg(1, memoryview(U[k]))
            buf.set_arg(2, memoryview(U[k + 1]))
            buf.set_res(0, memoryview(X[k + 1]))
            buf.set_res(1, memoryview(Y[k]))
            evaluate()
        call_buffered(sf.out, (X[-1], U[-1], p), (Y[-1],), self._buffers)
        return Y

    def _loop_sens(self, x0, S0, U, p):
        sf = self.sens_fn
        nx, ny, m = self.model.nx, self.model.ny, self.m
        x = [np.asarray(x0, float).ravel().copy(), np.empty(nx)]
        S = [as_f64(np.asarray(S0, float).T), np.empty((m, nx))]  # column-major nx x m
        Y = np.empty((self.n, ny))
        dY = np.empty((self.n, ny, m))
        p = as_f64(p)
        buf, evaluate, _ = _bind(self._buffers, sf.sens)
        buf.set_arg(4, memoryview(p))
        for k in range(self.n - 1):
            a, b = k % 2, (k + 1) % 2
            buf.set_arg(0, memoryview(x[a]))
            buf.set_arg(1, memoryview(S[a]))
            buf.set_arg(2, memoryview(U[k]))
            buf.set_arg(3, memoryview(U[k + 1]))
            buf.set_res(0, memoryview(x[b]))
            buf.set_res(1, memoryview(S[b]))
            buf.set_res(2, memoryview(Y[k]))
            buf.set_res(3, memoryview(dY[k]))
            evaluate()
        last = (self.n - 1) % 2
        call_buffered(sf.out_sens, (x[last], S[last], U[-1], p), (Y[-1], dY[-1]), self._buffers)
        return Y, dY


def build_simulator(model: OutputErrorModel, dt: float, n: int, wrt: Sequence[str] | None = None,
                    n_extra: int = 0, mode: str = "mapaccum", jit: bool = False,
                    jit_flags: Sequence[str] = ("-O3", "-march=native"), substeps: int = 1,
                    method: str = "auto", notes: list | None = None) -> Simulator:
    """Whole-record simulator for ``n`` samples spaced ``dt``.

    ``mode="mapaccum"`` (default): one MX function per evaluator, the per-sample function
    (:func:`sample_functions`: state step, sensitivity step and outputs in one expanded SX
    function) under ``Function.mapaccum``, so CasADi is called once per record evaluation;
    ``mode="loop"`` evaluates the per-sample ``Function`` from a Python loop into
    preallocated numpy buffers (for comparison).

    ``substeps`` RK4 steps per sample interval (linearly interpolated inputs); ``method`` the
    sensitivity formulation (:data:`SENS_METHODS`, ``auto``: the lowest
    :func:`operation_cost`, with the compiled-code cost model when ``jit``).

    ``jit=True`` (mapaccum mode) generates C for the per-sample functions plus a plain C loop
    over the samples (:func:`compile_native`), compiled with the system compiler once and
    cached across runs by source hash in :func:`cache_dir`; when no compiler works the
    uncompiled functions are used and ``notes`` (and ``Simulator.notes``) say why.  With the
    ``staged`` formulation and at least :data:`ROW_KERNEL_MIN_COLUMNS` sensitivity columns
    the compiled sensitivity loop is :func:`staged_source` (row-major, vectorised over the
    columns) instead of the loop over the SX function.
    """
    if n < 2:
        raise InputError(f"need at least 2 samples, got {n}")
    if mode not in ("mapaccum", "loop"):
        raise InputError(f"unknown simulator mode {mode!r}; valid: mapaccum, loop")
    wrt_t = tuple(model.params[i] for i in wrt_indices(model, wrt))
    sf = sample_functions(model, dt, wrt_t, n_extra, substeps, method,
                          compiled=bool(jit) and mode == "mapaccum")
    common = dict(substeps=sf.substeps, method=sf.method)
    if mode == "loop":
        return Simulator(model, float(dt), int(n), wrt_t, int(n_extra), sf, sf, mode, **common)
    m = len(wrt_t) + int(n_extra)
    own: list[str] = []
    staged = ((float(dt), tuple(wrt_indices(model, wrt_t)))
              if sf.method == "staged" and m >= ROW_KERNEL_MIN_COLUMNS else None)
    native = compile_native(model, sf, m, tuple(jit_flags), own, staged) if jit else None
    if jit and native is None and method == "auto":
        # no compiler: the formulation that is cheapest for the virtual machine
        sf = sample_functions(model, dt, wrt_t, n_extra, substeps, method)
        common = dict(substeps=sf.substeps, method=sf.method)
    # the compiled drivers take any record length; uncompiled: chunk functions
    sim_fn, sens_fn = (None, None) if native is not None else \
        _record_functions(model, sf, min(int(n), CHUNK_SAMPLES), m)
    if notes is not None:
        notes.extend(own)
    return Simulator(model, float(dt), int(n), wrt_t, int(n_extra), sim_fn, sens_fn, mode,
                     compiled=native is not None, notes=tuple(own), native=native, sample_fns=sf, **common)
