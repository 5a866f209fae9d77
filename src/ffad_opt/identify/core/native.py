"""Optional C compilation of the per-sample functions: C source generation, the on-disk
compile cache (keyed by source hash, graceful fallback when no compiler works) and the
``ctypes`` whole-record drivers (:class:`NativeRecord`).

Nothing is cached at module level; compiled code is cached on disk (:func:`cache_dir`).
"""
from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ffad_opt.errors import InputError

from .model import OutputErrorModel
from .sensitivity import SampleFunctions, output_jacobian, stage_jacobian

__all__ = [
    "cache_dir",
    "compile_source",
    "generated_source",
    "compile_drivers",
    "record_defines",
    "BUFFERS_C",
    "bind_drivers",
    "check_arrays",
    "loaded",
    "compile_cached",
    "NativeRecord",
    "staged_source",
    "compile_native",
]


def cache_dir():
    """``$FFAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/ffad-opt`` or ``~/.cache/ffad-opt`` (a
    private, per-process temporary directory when that is not writable)."""
    import os
    from pathlib import Path

    base = os.environ.get("FFAD_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "ffad-opt")
    try:
        Path(base).mkdir(parents=True, exist_ok=True)
        probe = Path(base) / f".write-test-{os.getpid()}"
        probe.touch()
        probe.unlink()
        return Path(base)
    except OSError:
        # never a shared, predictable location (another user could plant a library there):
        # a private directory of this process, so nothing is reused across runs
        import tempfile

        return Path(tempfile.mkdtemp(prefix="ffad-opt-cache-"))


def compile_source(src: str, flags: Sequence[str] = ("-O1",), notes: list | None = None,
                   prefix: str = "ffad_oe"):
    """Shared library compiled from the C source ``src`` once, cached by source hash in
    :func:`cache_dir` (``<prefix>_<hash>.so``); ``None`` (and a reason in ``notes``) when no
    C compiler works.  ``-march=native`` is dropped when the compiler refuses it."""
    import hashlib
    import os
    import platform
    import shutil
    import subprocess
    import time

    key = hashlib.sha256("\0".join([src, " ".join(flags), ca.__version__, platform.machine(),
                                    platform.node() if "-march=native" in flags else ""]).encode())
    key = key.hexdigest()[:20]
    d = cache_dir()
    so = d / f"{prefix}_{key}.so"
    if so.is_file():
        return so
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        if notes is not None:
            notes.append("no C compiler found: running the uncompiled simulator")
        return None
    tag = f"{os.getpid()}_{time.monotonic_ns()}"
    c_file, tmp_so = d / f"{prefix}_{key}_{tag}.c", d / f"{prefix}_{key}_{tag}.so"
    try:
        c_file.write_text(src)
        tries = [list(flags)]
        if "-march=native" in flags:  # not every compiler / target knows it
            tries.append([f for f in flags if f != "-march=native"])
        for i, fl in enumerate(tries):
            try:
                subprocess.run([cc, *fl, "-shared", "-fPIC", str(c_file), "-o", str(tmp_so), "-lm"],
                               check=True, capture_output=True, timeout=600)
                break
            except subprocess.CalledProcessError:
                if i == len(tries) - 1:
                    raise
        os.replace(tmp_so, so)
        return so
    except (OSError, subprocess.SubprocessError) as exc:
        if notes is not None:
            notes.append(f"C compilation failed, running uncompiled ({type(exc).__name__})")
        return None
    finally:
        for f in (c_file, tmp_so):
            try:
                f.unlink()
            except OSError:
                pass


def generated_source(functions: Sequence[ca.Function], name: str, notes: list | None = None) -> str | None:
    """C source of ``functions`` from one CasADi code generator called ``name``; ``None`` (a
    reason in ``notes``) when code generation fails."""
    try:
        cg = ca.CodeGenerator(name)
        for fn in functions:
            cg.add(fn)
        return cg.dump()
    except RuntimeError as exc:  # pragma: no cover
        if notes is not None:
            notes.append(f"code generation failed, running uncompiled ({exc})")
        return None


def compile_drivers(functions: Sequence[ca.Function], driver_source: str, flags: Sequence[str],
                    notes: list | None = None, prefix: str = "ffad_oe"):
    """Shared library of the C code of ``functions`` (:func:`generated_source`, generator
    ``prefix``) followed by ``driver_source``, compiled and cached (:func:`compile_source`);
    ``None`` (a reason in ``notes``) when code generation or the compiler fails."""
    src = generated_source(functions, prefix, notes)
    if src is None:
        return None
    return compile_source(src + driver_source, flags, notes, prefix=prefix)


def record_defines(nx: int, nu: int, ny: int, m: int) -> str:
    """The size macros ``NX NU NY M`` the record drivers are written in."""
    return f"#define NX {nx}\n#define NU {nu}\n#define NY {ny}\n#define M {m}\n"


#: C helper of the whole-record drivers, ``ffad_buffers``: one allocation holding the
#: argument / result pointers and work vectors of a CasADi function and ``nstate`` reals of
#: loop state (``*st``); nonzero when out of memory
BUFFERS_C = r"""
#include <stdlib.h>
#include <string.h>
static int ffad_buffers(casadi_int sz_arg, casadi_int sz_res, casadi_int sz_iw, casadi_int sz_w,
                        casadi_int nstate, void** mem, const casadi_real*** arg, casadi_real*** res,
                        casadi_int** iw, casadi_real** w, casadi_real** st) {
  size_t bytes = sizeof(casadi_real*) * (size_t)(sz_arg + sz_res) + sizeof(casadi_int) * (size_t)(sz_iw + 1)
               + sizeof(casadi_real) * (size_t)(sz_w + nstate + 1);
  char* p = (char*)malloc(bytes);
  if (!p) return 1;
  *mem = p;
  *arg = (const casadi_real**)p; p += sizeof(casadi_real*) * (size_t)sz_arg;
  *res = (casadi_real**)p; p += sizeof(casadi_real*) * (size_t)sz_res;
  *w = (casadi_real*)p; p += sizeof(casadi_real) * (size_t)sz_w;
  *st = (casadi_real*)p; p += sizeof(casadi_real) * (size_t)(nstate + 1);
  *iw = (casadi_int*)p;
  return 0;
}
"""


def bind_drivers(so, *drivers: tuple[str, int]):
    """The library ``so`` loaded through ``ctypes`` and its driver functions ``(name, k)``:
    ``int name(casadi_int n, k pointers)``; returns ``(library, [functions])``."""
    import ctypes

    lib = ctypes.CDLL(str(so))
    fns = []
    for name, k in drivers:
        fn = getattr(lib, name)
        fn.argtypes = [ctypes.c_longlong] + [ctypes.c_void_p] * k
        fn.restype = ctypes.c_int
        fns.append(fn)
    return lib, fns


def check_arrays(context: str, arrays) -> None:
    """Raise unless every ``(array, size, what)`` is a C-contiguous float64 array of ``size``
    entries (the C drivers trust the sizes)."""
    for a, size, what in arrays:
        if a.size != size or a.dtype != np.float64 or not a.flags.c_contiguous:
            raise InputError(f"{context}: {what} has {a.size} entries, expected {size}")


def loaded(make, notes: list | None, what: str):
    """``make()`` (the loaded library's wrapper), or ``None`` (a reason in ``notes``) when the
    library cannot be loaded (a corrupt cache entry)."""
    try:
        return make()
    except (OSError, AttributeError) as exc:  # pragma: no cover - corrupt cache entry
        if notes is not None:
            notes.append(f"cannot load {what}, running uncompiled ({exc})")
        return None


def compile_cached(functions: Sequence[ca.Function], flags: Sequence[str] = ("-O1",),
                   notes: list | None = None) -> list[ca.Function]:
    """C code of ``functions`` compiled once into a shared library cached by source hash.

    Returns ``ca.external`` functions with the same signatures, or the given functions
    unchanged when no C compiler works (``notes`` gets the reason).  The cache lives in
    :func:`cache_dir`; the code depends on the model structure, step and free-parameter set,
    not on parameter values or data.
    """
    so = compile_drivers(functions, "", flags, notes, prefix="ffad_oe")
    if so is None:
        return list(functions)
    try:
        return [ca.external(fn.name(), str(so)) for fn in functions]
    except RuntimeError as exc:  # pragma: no cover - corrupt cache entry
        if notes is not None:
            notes.append(f"cannot load compiled simulator, running uncompiled ({exc})")
        return list(functions)


_DRIVER = BUFFERS_C + r"""
/* Whole-record drivers: a plain C loop over the samples calling the per-sample functions
   (state, sensitivities and outputs of one sample interval), writing straight into the
   caller's arrays.  The last sample repeats u_{n-1} as u_n (its state step is unused). */

CASADI_SYMBOL_EXPORT int ffad_record_sim(casadi_int n, const casadi_real* x0, const casadi_real* U,
                                         const casadi_real* p, casadi_real* Y) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  const casadi_real** arg; casadi_real **res, *w, *st, *xc, *xn, *t; casadi_int* iw; void* mem;
  if (sample_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  if (ffad_buffers(sz_arg, sz_res, sz_iw, sz_w, 2 * NX, &mem, &arg, &res, &iw, &w, &st)) return 1;
  xc = st; xn = st + NX;
  memcpy(xc, x0, sizeof(casadi_real) * NX);
  for (k = 0; k < n; ++k) {
    arg[0] = xc; arg[1] = U + k * NU; arg[2] = U + (k + 1 < n ? k + 1 : k) * NU; arg[3] = p;
    res[0] = xn; res[1] = Y + k * NY;
    if (sample(arg, res, iw, w, 0)) { free(mem); return 1; }
    t = xc; xc = xn; xn = t;
  }
  free(mem);
  return 0;
}
"""

_DRIVER_SENS = r"""
CASADI_SYMBOL_EXPORT int ffad_record_sens(casadi_int n, const casadi_real* x0, const casadi_real* S0,
                                          const casadi_real* U, const casadi_real* p, casadi_real* Y,
                                          casadi_real* dYT) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  const casadi_real** arg; casadi_real **res, *w, *st, *xc, *xn, *Sc, *Sn, *t; casadi_int* iw; void* mem;
  if (sample_sens_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  if (ffad_buffers(sz_arg, sz_res, sz_iw, sz_w, 2 * NX * (M + 1), &mem, &arg, &res, &iw, &w, &st)) return 1;
  xc = st; xn = st + NX; Sc = st + 2 * NX; Sn = Sc + NX * M;
  memcpy(xc, x0, sizeof(casadi_real) * NX);
  memcpy(Sc, S0, sizeof(casadi_real) * NX * M);
  for (k = 0; k < n; ++k) {
    arg[0] = xc; arg[1] = Sc; arg[2] = U + k * NU; arg[3] = U + (k + 1 < n ? k + 1 : k) * NU; arg[4] = p;
    res[0] = xn; res[1] = Sn; res[2] = Y + k * NY; res[3] = dYT + k * NY * M;
    if (sample_sens(arg, res, iw, w, 0)) { free(mem); return 1; }
    t = xc; xc = xn; xn = t;
    t = Sc; Sc = Sn; Sn = t;
  }
  free(mem);
  return 0;
}

"""


class NativeRecord:
    """The compiled whole-record drivers (``ffad_record_sim`` / ``ffad_record_sens``) of one
    shared library, called through ``ctypes`` on numpy arrays (sizes checked here: the C code
    trusts them).  The record length is an argument, so one library serves any length."""

    def __init__(self, so, nx: int, nu: int, ny: int, npar: int, m: int, rows: bool = False):
        #: the sensitivity driver takes S0 row-major (nx, m) (else transposed, CasADi's layout)
        self.rows = bool(rows)

        self.path = str(so)
        self._lib, (self._sim, self._sens) = bind_drivers(so, ("ffad_record_sim", 4), ("ffad_record_sens", 6))
        self.sizes = (nx, nu, ny, npar, m)

    def _check(self, n, x0, U, p, S0=None):
        nx, nu, _, npar, m = self.sizes
        check_arrays("compiled simulator", ((x0, nx, "x0"), (U, n * nu, "U"), (p, npar, "p"))
                     + (((S0, nx * m, "S0"),) if S0 is not None else ()))

    def simulate(self, n: int, x0, U, p, Y) -> None:
        self._check(n, x0, U, p)
        if Y.shape != (n, self.sizes[2]) or not Y.flags.c_contiguous:
            raise InputError("compiled simulator: bad output array")
        if self._sim(n, x0.ctypes.data, U.ctypes.data, p.ctypes.data, Y.ctypes.data):
            raise RuntimeError("compiled simulator failed (out of memory?)")

    def sensitivities(self, n: int, x0, S0T, U, p, Y, dY) -> None:
        self._check(n, x0, U, p, S0T)
        _, _, ny, _, m = self.sizes
        if Y.shape != (n, ny) or dY.shape != (n, ny, m) or not (Y.flags.c_contiguous and dY.flags.c_contiguous):
            raise InputError("compiled simulator: bad output arrays")
        if self._sens(n, x0.ctypes.data, S0T.ctypes.data, U.ctypes.data, p.ctypes.data, Y.ctypes.data,
                      dY.ctypes.data):
            raise RuntimeError("compiled simulator failed (out of memory?)")


_STAGED_DRIVER = r"""
/* Staged forward sensitivities with the columns of S innermost (row-major, rows padded to
   MP columns): the CasADi-generated Jacobians of f and g (ffad_fj, ffad_gj: the values of
   their structural nonzeros) are applied to all columns at once, one loop over the columns
   per row of the Jacobian (vectorised by the compiler), with the RK4 stage combination in
   the same loop; the SX code of sample_sens multiplies one scalar at a time.  Same
   recursion as the "staged" formulation (rounding differs in the summation order only). */
/* rows of S padded to an even number of columns (pairs of doubles; padding to 4 measured
   slower for 5 columns) */
#define MP (((M) + 1) / 2 * 2)
static inline void ffad_fxS(const int st, const casadi_real* restrict fx, const casadi_real* restrict fp,
                            casadi_real* restrict Pd, const casadi_real* restrict Si, casadi_real* restrict S,
                            casadi_real* restrict Sa, casadi_real* restrict So) {
  casadi_int j;
FXS_BODY
}

static void ffad_gxS(const casadi_real* restrict gx, const casadi_real* restrict gp, casadi_real* restrict Pg,
                     const casadi_real* restrict Si, casadi_real* restrict So) {
  casadi_int j;
GXS_BODY
}

CASADI_SYMBOL_EXPORT int ffad_record_sens(casadi_int n, const casadi_real* x0, const casadi_real* S0,
                                          const casadi_real* U, const casadi_real* p, casadi_real* Y,
                                          casadi_real* dY) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, k, i, j, st;
  const casadi_real** arg; casadi_real **res, *w, *buf, *x, *xs, *ka, *f, *S, *T1, *T2, *Sa, *Pd, *Pg, *fx, *fp,
    *gx, *gp, *ua, *ub, *um, *Dg; casadi_int* iw; void* mem;
  const casadi_real *uk, *uk1;
  if (ffad_fj_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  if (ffad_gj_work(&a2, &r2, &i2, &w2)) return 1;
  if (a2 > sz_arg) sz_arg = a2;
  if (r2 > sz_res) sz_res = r2;
  if (i2 > sz_iw) sz_iw = i2;
  if (w2 > sz_w) sz_w = w2;
  st = 4 * NX + 5 * NX * MP + NNZ_FX + NNZ_FP + NNZ_GX + NNZ_GP + 3 * NU + 2 * NY * MP + 4;
  if (ffad_buffers(sz_arg, sz_res, sz_iw, sz_w, st, &mem, &arg, &res, &iw, &w, &buf)) return 1;
  x = buf; xs = x + NX; ka = xs + NX; f = ka + NX; S = f + NX; T1 = S + NX * MP; T2 = T1 + NX * MP;
  Sa = T2 + NX * MP; Pd = Sa + NX * MP; fx = Pd + NX * MP; fp = fx + NNZ_FX; gx = fp + NNZ_FP; gp = gx + NNZ_GX;
  ua = gp + NNZ_GP; ub = ua + NU; um = ub + NU; Dg = um + NU; Pg = Dg + NY * MP;
  for (j = 0; j < NX * MP; ++j) Pd[j] = 0;
  for (j = 0; j < NY * MP; ++j) Pg[j] = 0;
  memcpy(x, x0, sizeof(casadi_real) * NX);
  for (j = 0; j < NX * MP; ++j) S[j] = 0;
  for (i = 0; i < NX; ++i) memcpy(S + i * MP, S0 + i * M, sizeof(casadi_real) * M);
  for (k = 0; k < n; ++k) {
    uk = U + k * NU; uk1 = U + (k + 1 < n ? k + 1 : k) * NU;
    arg[0] = x; arg[1] = uk; arg[2] = p; res[0] = Y + k * NY; res[1] = gx; res[2] = gp;
    if (ffad_gj(arg, res, iw, w, 0)) { free(mem); return 1; }
    ffad_gxS(gx, gp, Pg, S, Dg);
    for (i = 0; i < NY; ++i) memcpy(dY + (k * NY + i) * M, Dg + i * MP, sizeof(casadi_real) * M);
    if (k + 1 == n) break;  /* the state after the last sample is not needed */
    for (i = 0; i < NS; ++i) {
      for (j = 0; j < NU; ++j) {
        ua[j] = i == 0 ? uk[j] : uk[j] + (uk1[j] - uk[j]) * ((double)i / NS);
        ub[j] = i + 1 == NS ? uk1[j] : uk[j] + (uk1[j] - uk[j]) * ((double)(i + 1) / NS);
        um[j] = 0.5 * (ua[j] + ub[j]);
      }
      for (st = 0; st < 4; ++st) {
        arg[0] = st == 0 ? x : xs; arg[1] = st == 0 ? ua : st == 3 ? ub : um; arg[2] = p;
        res[0] = f; res[1] = fx; res[2] = fp;
        if (ffad_fj(arg, res, iw, w, 0)) { free(mem); return 1; }
        if (st == 0) {
          ffad_fxS(0, fx, fp, Pd, S, S, Sa, T1);
          for (j = 0; j < NX; ++j) { ka[j] = f[j]; xs[j] = x[j] + (0.5 * H) * f[j]; }
        } else if (st == 1) {
          ffad_fxS(1, fx, fp, Pd, T1, S, Sa, T2);
          for (j = 0; j < NX; ++j) { ka[j] += 2.0 * f[j]; xs[j] = x[j] + (0.5 * H) * f[j]; }
        } else if (st == 2) {
          ffad_fxS(2, fx, fp, Pd, T2, S, Sa, T1);
          for (j = 0; j < NX; ++j) { ka[j] += 2.0 * f[j]; xs[j] = x[j] + H * f[j]; }
        } else {
          ffad_fxS(3, fx, fp, Pd, T1, S, Sa, T2);
          for (j = 0; j < NX; ++j) x[j] += (H / 6.0) * (ka[j] + f[j]);
        }
      }
    }
  }
  free(mem);
  return 0;
}
"""


def _sparse_product_c(sp: ca.Sparsity, val: str, src: str, direct: ca.Sparsity, stmt: str,
                      pd: str = "Pd") -> str:
    """C loops over the ``MP`` columns, one per row ``r`` of ``sp``: ``d = Pd[r, j] + sum_k
    val[k] src[c_k, j]`` (the nonzeros ``k = (r, c_k)`` of the row; ``Pd``: the direct term,
    only in rows where ``direct`` has nonzeros), then ``stmt`` with ``i = r * MP + j``."""
    colind, row = sp.colind(), sp.row()
    terms: list[list[str]] = [[] for _ in range(sp.size1())]
    for c in range(sp.size2()):
        for k in range(colind[c], colind[c + 1]):
            terms[row[k]].append(f"{val}[{k}] * {src}[{c} * MP + j]")
    drows = set(direct.row())
    lines = []
    for r, t in enumerate(terms):
        t = ([f"{pd}[{r} * MP + j]"] if r in drows else []) + t
        lines.append(f"  for (j = 0; j < MP; ++j) {{ const casadi_int i = {r} * MP + j; "
                     f"const casadi_real d = {' + '.join(t) if t else '0'}; {stmt} }}")
    return "\n".join(lines)


def _direct_c(sp: ca.Sparsity, val: str, pd: str = "Pd") -> str:
    """C lines ``Pd[r, c] = val[k]`` for the nonzeros of ``sp`` (the direct parameter term)."""
    colind, row = sp.colind(), sp.row()
    return "\n".join(f"  {pd}[{row[k]} * MP + {c}] = {val}[{k}];"
                      for c in range(sp.size2()) for k in range(colind[c], colind[c + 1]))


def staged_source(model: OutputErrorModel, dt: float, substeps: int, idx: list[int], m: int) -> str:
    """C source of the row-major staged sensitivity driver ``ffad_record_sens`` (its
    Jacobian functions ``ffad_fj`` / ``ffad_gj`` are added to the code generator by the
    caller; see :func:`compile_native`)."""
    fj = stage_jacobian(model, idx)
    gj = output_jacobian(model, idx)
    fx, fp, gx, gp = fj.sparsity_out(1), fj.sparsity_out(2), gj.sparsity_out(1), gj.sparsity_out(2)
    stmts = ("Sa[i] = d; So[i] = S[i] + (0.5 * H) * d;", "Sa[i] += 2.0 * d; So[i] = S[i] + (0.5 * H) * d;",
             "Sa[i] += 2.0 * d; So[i] = S[i] + H * d;", "S[i] += (H / 6.0) * (Sa[i] + d);")
    body_f = "\n".join(f"  if (st == {k}) {{\n" + _sparse_product_c(fx, "fx", "Si", fp, st) + "\n  }"
                        for k, st in enumerate(stmts))
    body_f = _direct_c(fp, "fp") + "\n" + body_f
    body_g = _direct_c(gp, "gp", "Pg") + "\n" + _sparse_product_c(gx, "gx", "Si", gp, "So[i] = d;", "Pg")
    defs = (f"#define NS {int(substeps)}\n#define H {float(dt) / int(substeps)!r}\n"
            f"#define NNZ_FX {fx.nnz()}\n#define NNZ_FP {max(fp.nnz(), 1)}\n"
            f"#define NNZ_GX {gx.nnz()}\n#define NNZ_GP {max(gp.nnz(), 1)}\n")
    return defs + _STAGED_DRIVER.replace("FXS_BODY", body_f).replace("GXS_BODY", body_g)


def _renamed(fn: ca.Function, name: str) -> ca.Function:
    ins = fn.sx_in()
    return ca.Function(name, ins, fn.call(ins))


def compile_native(model: OutputErrorModel, sf: "SampleFunctions", m: int, flags: Sequence[str],
                   notes: list | None = None, staged: tuple | None = None) -> NativeRecord | None:
    """C code of the per-sample functions plus the whole-record driver loops, compiled and
    cached (:func:`compile_source`); ``None`` when no compiler works.

    ``staged=(dt, idx)`` (the "staged" formulation): the sensitivity driver is
    :func:`staged_source` (columns of ``S`` innermost, vectorised) instead of the loop over
    the SX function ``sf.sens``; its initial sensitivities are then row-major ``(nx, m)``."""
    if staged is None:
        functions = [sf.step, sf.sens]
    else:
        functions = [sf.step, _renamed(stage_jacobian(model, list(staged[1])), "ffad_fj"),
                     _renamed(output_jacobian(model, list(staged[1])), "ffad_gj")]
    sens_src = _DRIVER_SENS if staged is None else staged_source(model, staged[0], sf.substeps,
                                                                 list(staged[1]), m)
    so = compile_drivers(functions, record_defines(model.nx, model.nu, model.ny, m) + _DRIVER + sens_src,
                         flags, notes, prefix="ffad_oe")
    if so is None:
        return None
    return loaded(lambda: NativeRecord(so, model.nx, model.nu, model.ny, model.np, m, rows=staged is not None),
                  notes, "compiled simulator")
