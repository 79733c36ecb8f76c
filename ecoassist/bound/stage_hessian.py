"""The Tier B NLP's Lagrangian Hessian assembled from one stage's, compiled once.

CasADi's own Hessian of the NLP is the SX graph of all stages (77 710 instructions a stage, run by its
virtual machine: ~40 % of a solve), and compiled whole it is C that gcc cannot build here (~70 MB, over
18 GB of memory). But the stages couple only through their inputs: the Lagrangian is Σ_k ℓ_k(y_k) with
y_k = (v_k, z_k, T_k, T_prev, w_k, w_prev, e_k) read off the variables (the engaged share e_k is a
variable of its own for that reason) and parameters, plus the shift shares' rows, which depend on the
weights alone. So the Hessian is Σ_k D_kᵀ ∇²ℓ_k D_k (D_k a selection with the variables' scales) plus
the shift part: one stage's Hessian (a small SX function, compiled by gcc in seconds), mapped over the
stages and scattered into the NLP's sparsity by a constant matrix.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np


def gcc_library(source: Path, flags: tuple[str, ...], library_dir: str | None, stem: str) -> str:
    """`source` compiled by gcc into a shared library named by a hash of the code and flags, kept under
    `library_dir` (compiled once per shape), else in a fresh temporary directory the caller loads from."""
    digest = hashlib.sha256(source.read_bytes() + " ".join(flags).encode()).hexdigest()[:16]
    directory = Path(library_dir) if library_dir else Path(tempfile.mkdtemp(prefix=f"{stem}_"))
    lib = directory / f"{stem}_{digest}.so"
    if not lib.exists():
        directory.mkdir(parents=True, exist_ok=True)
        part = lib.with_suffix(f".{os.getpid()}.part")
        subprocess.run(["gcc", *flags, "-shared", "-fPIC", str(source), "-o", str(part), "-lm"],
                       check=True, capture_output=True)
        os.replace(part, lib)  # atomic: a killed compile leaves no half library
    return str(lib)


def compiled(fn: ca.Function, flags: tuple[str, ...], library_dir: str | None) -> ca.Function:
    """One CasADi function as C, compiled and loaded back (`ca.external`)."""
    with tempfile.TemporaryDirectory() as tmp:
        here = os.getcwd()
        os.chdir(tmp)  # the code generator writes into the working directory
        try:
            fn.generate(f"{fn.name()}.c")
        finally:
            os.chdir(here)
        lib = gcc_library(Path(tmp) / f"{fn.name()}.c", flags, library_dir, fn.name())
    return ca.external(fn.name(), lib)


def stage_hessian(stage: ca.Function, n_local: int) -> ca.Function:
    """∇²_y ℓ for ℓ = c_f·reward + c_v·v_end + c_z·z_end + c_gᵀ·rows of one stage, y its first `n_local`
    inputs stacked (the ones read off the variables), in its structural sparsity (denser blocks make IPOPT's
    factorisations dearer): (y, the other inputs, c_f, c_v, c_z, c_g) -> H."""
    ins = [stage.sx_in(i) for i in range(stage.n_in())]
    out = dict(zip(stage.name_out(), stage.call(ins), strict=True))
    c_f, c_v, c_z = ca.SX.sym("c_f"), ca.SX.sym("c_v"), ca.SX.sym("c_z")
    c_g = ca.SX.sym("c_g", out["ineq"].numel())
    ell = c_f * out["reward"] + c_v * out["v_end"] + c_z * out["z_end"] + ca.dot(c_g, out["ineq"])
    y = ca.vertcat(*ins[:n_local])
    hess, _ = ca.hessian(ell, y)
    return ca.Function("tier_b_stage_hessian", [y, *ins[n_local:], c_f, c_v, c_z, c_g], [hess])


def scatter(block: ca.Sparsity, index: np.ndarray, scale: np.ndarray, n_x: int) -> tuple[ca.Sparsity, ca.DM]:
    """The upper triangle of Σ_k D_kᵀ H_k D_k as a constant map from the blocks' nonzeros (each block of the
    sparsity `block`, in CasADi's column-major order, block after block): `index` (K, n_y) the variable each
    block input reads (−1: a parameter), `scale` (K, n_y) its scale. Each off-diagonal pair is taken once,
    from the entry with the smaller variable index, the Hessian blocks being symmetric."""
    K, _ = index.shape
    pattern = list(zip(block.get_triplet()[0], block.get_triplet()[1], strict=True))  # (row, col) per nonzero
    rows, cols, src, val = [], [], [], []
    for k in range(K):
        for q, (a, b) in enumerate(pattern):
            i, j = index[k, a], index[k, b]
            if i < 0 or j < 0 or i > j:
                continue
            rows.append(i)
            cols.append(j)
            src.append(k * len(pattern) + q)
            val.append(scale[k, a] * scale[k, b])
    pairs = sorted(set(zip(rows, cols, strict=True)), key=lambda rc: (rc[1], rc[0]))  # column-major
    sp = ca.Sparsity.triplet(n_x, n_x, [r for r, _ in pairs], [c for _, c in pairs])
    nz = {rc: q for q, rc in enumerate(pairs)}  # (row, col) -> its nonzero (several stages may share one)
    m = ca.DM.triplet([nz[rc] for rc in zip(rows, cols, strict=True)], src, val, sp.nnz(), K * len(pattern))
    return sp, m
