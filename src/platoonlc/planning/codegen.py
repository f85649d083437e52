"""Compiled CasADi Functions of the fast backend.

The QP of one SQP step in HPIPM's stage form (:func:`~platoonlc.planning.backends.stage_blocks`)
costs about 150 µs a call interpreted at N = 80. Generated as C and compiled it costs about
20 µs, but the Function of the whole horizon is one straight-line C function of ~45,000
operations that gcc takes half a minute to compile. Its stages are alike, so here it is
built from the stages of a problem of horizon 3 instead: its stage 0 for stage 0, its
stage 1 (a middle stage) mapped over stages 1..N-2, its stages 2 and 3 for N-1 and N. The
generated code holds each stage once and loops over the middle ones; it compiles in a few
seconds and computes the same numbers (tests/planning/test_codegen.py).

Compiled libraries are cached by a hash of their C source
(``~/.cache/platoonlc/codegen``, or ``PLATOONLC_CACHE_DIR``), so each parameter set
compiles once per machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from platoonlc.config import PlannerParams
from platoonlc.planning.problem import NP_FIXED, Layout

#: Horizon of the small problem whose stages are mapped (stage 0, a middle stage, the last
#: two).
SMALL_N = 3
#: gcc flags of the generated code: -O2 without fast-math, so the arithmetic is IEEE's.
CFLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    env = os.environ.get("PLATOONLC_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "platoonlc" / "codegen"


def compiler() -> str | None:
    """The C compiler, or None (then the Functions stay interpreted)."""
    if os.environ.get("PLATOONLC_CODEGEN", "1") == "0":
        return None
    return shutil.which("gcc") or shutil.which("cc")


def _stage_index(n: int, small: Layout, lay: Layout, o: int):
    """Indices into the big problem's (w, p, g) of each entry of the small problem's, its
    stage j standing for the big stage o + j."""
    w = np.empty(small.nw, int)
    for j in range(small.n + 1):
        w[small.x_idx(j)] = np.arange(lay.x_idx(o + j).start, lay.x_idx(o + j).stop)
        if j < small.n:
            w[small.u_idx(j)] = np.arange(lay.u_idx(o + j).start, lay.u_idx(o + j).stop)
    g = np.concatenate([np.arange((o + j) * lay.ng_stage, (o + j + 1) * lay.ng_stage)
                        for j in range(small.n)])
    m = small.n
    p = np.concatenate([
        np.arange(NP_FIXED),
        NP_FIXED + o + np.arange(m),  # kappa
        *(NP_FIXED + n + r * (n + 1) + o + np.arange(m + 1) for r in range(3)),  # refs
    ])
    return w, p, g


def mapped_blocks(pp: PlannerParams, steer_accel: bool,
                  small_blocks: Callable[[PlannerParams], ca.Function]) -> ca.Function | None:
    """The stage-form QP data of horizon ``pp.horizon`` as an MX Function of (w, p, lbx,
    ubx, lbg, ubg) built from the stages of a problem of horizon SMALL_N;
    ``small_blocks(pp_small)`` gives that problem's Function (the same inputs, the
    blocks). None if the horizon is too short to map."""
    n = pp.horizon
    if n < SMALL_N + 1:
        return None
    lay, small = Layout(n, steer_accel), Layout(SMALL_N, steer_accel)
    f_small = small_blocks(dataclasses.replace(pp, horizon=SMALL_N))
    rec = f_small.nnz_out(0) // (SMALL_N + 1)
    ins = f_small.sx_in()
    out = f_small.call(ins)[0]

    def stages(j0: int, j1: int) -> ca.Function:
        return ca.Function(f"rti_stages_{j0}_{j1}", ins, [out[j0 * rec:j1 * rec]])

    first, middle, last = stages(0, 1), stages(1, 2), stages(2, SMALL_N + 1)
    W, P = ca.MX.sym("w", lay.nw), ca.MX.sym("p", lay.np)
    LBX, UBX = ca.MX.sym("lbx", lay.nw), ca.MX.sym("ubx", lay.nw)
    LBG, UBG = ca.MX.sym("lbg", lay.ng), ca.MX.sym("ubg", lay.ng)

    def args(offsets: list[int]):
        idx = [_stage_index(n, small, lay, o) for o in offsets]
        cols = len(offsets)

        def take(v, which):
            k = np.stack([i[which] for i in idx], axis=1)  # (entries, cols)
            return ca.reshape(v[k.ravel(order="F").tolist()], k.shape[0], cols)

        return [take(W, 0), take(P, 1), take(LBX, 0), take(UBX, 0), take(LBG, 2),
                take(UBG, 2)]

    mid = middle.map(n - 2, "serial")(*args(list(range(0, n - 2))))
    blocks = ca.vertcat(first(*args([0])), ca.vec(mid), last(*args([n - SMALL_N])))
    return ca.Function("rti_qp_blocks_mapped", [W, P, LBX, UBX, LBG, UBG], [blocks])


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` generated as C, compiled (cached by the hash of the source) and loaded; the
    same Function interpreted if there is no compiler or the compile fails."""
    cc = compiler()
    if cc is None:
        return fun
    with tempfile.TemporaryDirectory() as tmp:
        name = fun.name()
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fun)
        src = Path(gen.generate(f"{tmp}/"))
        code = src.read_bytes()
        key = hashlib.sha256(code + " ".join(CFLAGS).encode()).hexdigest()[:20]
        lib = cache_dir() / f"{name}-{key}.so"
        if not lib.is_file():
            lib.parent.mkdir(parents=True, exist_ok=True)
            part = lib.with_suffix(f".{os.getpid()}.tmp")
            try:
                subprocess.run([cc, *CFLAGS, str(src), "-lm", "-o", str(part)], check=True,
                               capture_output=True)
                os.replace(part, lib)  # atomic: parallel workers may compile the same
            except (subprocess.CalledProcessError, OSError):
                part.unlink(missing_ok=True)
                return fun
    return ca.external(fun.name(), str(lib))
