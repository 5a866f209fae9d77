"""Compiled whole-record drivers of the output-corrected (filter) recursion: the C code of the
per-sample functions of :func:`~.recursion.filter_sample_functions` plus a plain C loop
over the samples, compiled once and cached on disk (:func:`~ffad_opt.identify.core.native.compile_drivers`), called
through ``ctypes`` (:class:`NativeFilterRecord`).

The record length is an argument of the loop, so one library serves every record (segment,
log, campaign) of the same model structure, free-parameter set and output set, and building
it costs the code generation of one sample (milliseconds) instead of a ``mapaccum`` over the
record (about 0.5 s per function for a 20 s FFAD log).  The arithmetic is that of the
per-sample functions, as in the ``mapaccum`` evaluators; both read and write the same array
layouts (CasADi column-major: ``U`` ``(N, nu)`` C order, ``K`` transposed, ``S0``
transposed, ``D`` ``(m, ny, nx)``, ``Y`` ``(N, ny)``, ``dY`` ``(N, ny, m)``).
"""
from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ...core.native import BUFFERS_C, bind_drivers, check_arrays, compile_drivers, loaded, record_defines

__all__ = ["NativeFilterRecord", "compile_filter_record"]

_DRIVER = BUFFERS_C + r"""
/* Whole-record filter recursion: per sample k the per-sample function (fsample /
   fsample_sens) maps (x~_k, [S~_k], u_k, u_{k+1}, p, z_k, K[, D]) to (x~_{k+1}, [S~_{k+1}],
   y~_k[, dy~_k']).  The last sample repeats u_{n-1} as u_n (its state step is unused). */
CASADI_SYMBOL_EXPORT int ffad_filter_sim(casadi_int n, const casadi_real* x0, const casadi_real* U,
                                         const casadi_real* Z, const casadi_real* p, const casadi_real* K,
                                         casadi_real* Y) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  const casadi_real** arg; casadi_real **res, *w, *st, *xc, *xn, *t; casadi_int* iw; void* mem;
  if (fsample_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  if (ffad_buffers(sz_arg, sz_res, sz_iw, sz_w, 2 * NX, &mem, &arg, &res, &iw, &w, &st)) return 1;
  xc = st; xn = st + NX;
  memcpy(xc, x0, sizeof(casadi_real) * NX);
  for (k = 0; k < n; ++k) {
    arg[0] = xc; arg[1] = U + k * NU; arg[2] = U + (k + 1 < n ? k + 1 : k) * NU; arg[3] = p;
    arg[4] = Z + k * NY; arg[5] = K;
    res[0] = xn; res[1] = Y + k * NY;
    if (fsample(arg, res, iw, w, 0)) { free(mem); return 1; }
    t = xc; xc = xn; xn = t;
  }
  free(mem);
  return 0;
}

CASADI_SYMBOL_EXPORT int ffad_filter_sens(casadi_int n, const casadi_real* x0, const casadi_real* S0,
                                          const casadi_real* U, const casadi_real* Z, const casadi_real* p,
                                          const casadi_real* K, const casadi_real* D, casadi_real* Y,
                                          casadi_real* dYT) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  const casadi_real** arg; casadi_real **res, *w, *st, *xc, *xn, *Sc, *Sn, *t; casadi_int* iw; void* mem;
  if (fsample_sens_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  /* one argument slot more: arg[7] (D) is set even when the function has no D input */
  if (ffad_buffers(sz_arg + 1, sz_res, sz_iw, sz_w, 2 * NX * (M + 1), &mem, &arg, &res, &iw, &w, &st)) return 1;
  xc = st; xn = st + NX; Sc = st + 2 * NX; Sn = Sc + NX * M;
  memcpy(xc, x0, sizeof(casadi_real) * NX);
  memcpy(Sc, S0, sizeof(casadi_real) * NX * M);
  for (k = 0; k < n; ++k) {
    arg[0] = xc; arg[1] = Sc; arg[2] = U + k * NU; arg[3] = U + (k + 1 < n ? k + 1 : k) * NU; arg[4] = p;
    arg[5] = Z + k * NY; arg[6] = K; arg[7] = D;
    res[0] = xn; res[1] = Sn; res[2] = Y + k * NY; res[3] = dYT + k * NY * M;
    if (fsample_sens(arg, res, iw, w, 0)) { free(mem); return 1; }
    t = xc; xc = xn; xn = t;
    t = Sc; Sc = Sn; Sn = t;
  }
  free(mem);
  return 0;
}
"""


class NativeFilterRecord:
    """The compiled drivers ``ffad_filter_sim`` / ``ffad_filter_sens`` of one shared library,
    called through ``ctypes`` on numpy arrays already in the CasADi layouts (sizes and layout
    checked here: the C code trusts them)."""

    def __init__(self, so, nx: int, nu: int, ny: int, npar: int, m: int, gain_sensitivity: bool):
        self.path = str(so)
        self._lib, (self._sim, self._sens) = bind_drivers(so, ("ffad_filter_sim", 6), ("ffad_filter_sens", 9))
        self.sizes = (nx, nu, ny, npar, m)
        self.gain_sensitivity = bool(gain_sensitivity)
        self._zero = np.zeros(1)   # D of a fixed-gain record (not read)

    @staticmethod
    def _check(arrays):
        check_arrays("compiled filter record", arrays)

    def simulate(self, n: int, x0, U, Z, p, KT, Y) -> None:
        nx, nu, ny, npar, _ = self.sizes
        self._check(((x0, nx, "x0"), (U, n * nu, "U"), (Z, n * ny, "Z"), (p, npar, "p"), (KT, nx * ny, "K"),
                     (Y, n * ny, "Y")))
        if self._sim(n, x0.ctypes.data, U.ctypes.data, Z.ctypes.data, p.ctypes.data, KT.ctypes.data,
                     Y.ctypes.data):
            raise RuntimeError("compiled filter record failed (out of memory?)")

    def sensitivities(self, n: int, x0, S0T, U, Z, p, KT, DT, Y, dY) -> None:
        nx, nu, ny, npar, m = self.sizes
        D = DT if self.gain_sensitivity else self._zero
        self._check(((x0, nx, "x0"), (S0T, nx * m, "S0"), (U, n * nu, "U"), (Z, n * ny, "Z"), (p, npar, "p"),
                     (KT, nx * ny, "K"), (Y, n * ny, "Y"), (dY, n * ny * m, "dY"))
                    + (((D, nx * ny * m, "D"),) if self.gain_sensitivity else ()))
        if self._sens(n, x0.ctypes.data, S0T.ctypes.data, U.ctypes.data, Z.ctypes.data, p.ctypes.data,
                      KT.ctypes.data, D.ctypes.data, Y.ctypes.data, dY.ctypes.data):
            raise RuntimeError("compiled filter record failed (out of memory?)")


def compile_filter_record(step: ca.Function, sens: ca.Function, nx: int, nu: int, ny: int, npar: int, m: int,
                          gain_sensitivity: bool, flags: Sequence[str] = ("-O2",),
                          notes: list | None = None) -> NativeFilterRecord | None:
    """The per-sample functions ``step`` (``fsample``) and ``sens`` (``fsample_sens``) and the
    record loops compiled (cached by source hash); ``None`` (a reason in ``notes``) when code
    generation or the compiler fails, so the caller falls back to the ``mapaccum`` evaluators."""
    so = compile_drivers([step, sens], record_defines(nx, nu, ny, m) + _DRIVER, flags, notes, prefix="ffad_filter")
    if so is None:
        return None
    return loaded(lambda: NativeFilterRecord(so, nx, nu, ny, npar, m, gain_sensitivity), notes,
                  "the compiled filter record")
