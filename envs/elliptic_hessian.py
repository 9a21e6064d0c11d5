"""The Newton solver's Hessian under elliptic cones, block by block (MJX-JAX 4.2.0 builds it densely).

MJX's `solver._update_gradient` forms, for Newton with elliptic cones, the dense nefc x nefc matrix
`C = diag(efc_D * active)`, adds each cone's (condim x condim) Hessian into it with one `.at[].add` per
contact, and returns `H = M + J' C J`. For jaco (112 contacts, nefc = 398) that is 112 scatters into a
398 x 398 matrix per env at every Newton iteration of every substep. On an H100 jaco's step grew with the batch
(83 ms per control step at B = 16, 776 ms at B = 160), and its profile's top kernels were dynamic-update-slice
fusions whose time fits a rewrite of the whole batched matrix per scatter (scripts/profile_env_step.py,
docs/BENCHMARKS.md, sixtieth session; an inference until stage envs_jaco_hessian times both on the GPU).

The same H without the dense C: `M + J' diag(efc_D * active) J + sum_c J_c' H_c J_c`, where J_c holds the
condim rows of contact c (static addresses) and H_c is its cone Hessian. Contacts are grouped by condim, so
each group is one gather and one einsum. Only the order of the additions differs, i.e. the result equals
MJX's to float rounding (tests/test_elliptic_hessian.py). Every other case (pyramidal cones, CG, capstan
friction) goes to MJX's own function unchanged.

`install()` replaces `mujoco.mjx._src.solver._update_gradient` (looked up as a module global by `solve` and
`Context.create` when they are traced); `envs` calls it at import. It checks the signature it replaces and
refuses an MJX whose function differs.
"""
from __future__ import annotations

import inspect

import jax
import jax.numpy as jnp
import numpy as np
from mujoco.mjx._src import solver, support
from mujoco.mjx._src.types import ConeType, SolverType

_MJX_UPDATE_GRADIENT = solver._update_gradient
_EXPECTED_PARAMETERS = ("m", "d", "ctx", "use_while_gate")


def cone_blocks(contact_dim: np.ndarray, efc_address: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(cone indices, efc rows [n, condim])] per condim, for the contacts with condim > 1 (MJX's cone order:
    ctx.h[i] is the i-th such contact). Static: MJX fixes the contact list and its rows at put_data."""
    dim = np.asarray(contact_dim)
    address = np.asarray(efc_address)[dim > 1]
    dim = dim[dim > 1]
    return [(np.flatnonzero(dim == condim), address[dim == condim][:, None] + np.arange(condim))
            for condim in np.unique(dim)]


def newton_hessian_elliptic(m, d, ctx) -> jax.Array:
    """H = M + J' diag(efc_D * active) J + sum over cones of J_c' H_c J_c   [nv, nv]."""
    efc_j = d._impl.efc_J  # [nefc, nv]
    h = (efc_j.T * (d._impl.efc_D * ctx.active)) @ efc_j
    for cones, rows in cone_blocks(d._impl.contact.dim, d._impl.contact.efc_address):
        condim = rows.shape[1]
        j_c = efc_j[rows]  # [n, condim, nv]
        h_c = ctx.h[cones, :condim, :condim]  # [n, condim, condim]
        h = h + jnp.einsum("nki,nkl,nlj->ij", j_c, h_c, j_c)
    return support.full_m(m, d) + h


def update_gradient(m, d, ctx, use_while_gate: bool = False):
    """Drop-in for MJX's `_update_gradient`: Newton + elliptic without the dense cone matrix, else MJX's."""
    if (m.opt.solver != SolverType.NEWTON or m.opt.cone != ConeType.ELLIPTIC
            or solver._has_capstan(m, d)):
        return _MJX_UPDATE_GRADIENT(m, d, ctx, use_while_gate)
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    h = newton_hessian_elliptic(m, d, ctx)
    h_sym = (h + h.T) * 0.5  # as MJX: symmetrised before the Cholesky factorisation
    mgrad = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h_sym), grad)
    return ctx.replace(grad=grad, Mgrad=mgrad)


def install() -> None:
    """Make MJX's solver use `update_gradient` (idempotent)."""
    params = tuple(inspect.signature(_MJX_UPDATE_GRADIENT).parameters)
    if params != _EXPECTED_PARAMETERS:
        raise RuntimeError(f"mujoco.mjx _update_gradient{params} is not the MJX 4.2.0 function this replaces "
                           f"{_EXPECTED_PARAMETERS}: check envs/elliptic_hessian.py against the installed MJX")
    solver._update_gradient = update_gradient


def uninstall() -> None:
    """Back to MJX's dense Hessian (A/B timings: `--hessian dense` of scripts/benchmark_envs.py)."""
    solver._update_gradient = _MJX_UPDATE_GRADIENT


def installed() -> bool:
    return solver._update_gradient is update_gradient


HESSIANS = ("blocks", "dense")


def use(kind: str) -> None:
    """"blocks": this module's Newton Hessian (the envs default); "dense": MJX's own. Takes effect for functions
    traced afterwards (a jitted function keeps the one it was traced with)."""
    if kind not in HESSIANS:
        raise ValueError(f"unknown Hessian {kind!r}; choose one of {HESSIANS}")
    (install if kind == "blocks" else uninstall)()
