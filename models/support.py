"""The support surface under a view (the table) and what stands on it: one robust polynomial fit.

Depth alone says how far a pixel is; what matters for grasping is how high it stands above the
table it lies on. Every part that asks "what is on the table" (the depth channel of the network
input, the objects the answer is dealt over, the view that frames them, the composites' tables)
measures height against this fit.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["MAX_SUPPORT_DEGREE", "OBJECT_HEIGHT_M", "VIEW_SUPPORT_DEGREE", "height_above", "support_surface"]

# Above 6 the fitted surface starts to follow objects a tenth of the view wide instead of passing under them.
MAX_SUPPORT_DEGREE = 6
# Of the fits that find objects (the object view, the objects of an answer, the composites' tables):
# a quadratic leaves Cornell's range-depth table 1-2 cm "up" along a ridge (docs/measurements.md, "Support surface").
VIEW_SUPPORT_DEGREE = 4
OBJECT_HEIGHT_M = 0.015  # above the fitted support: an object, not the support fit's residual (docs/measurements.md)


def _monomials(degree: int) -> list[tuple[int, int]]:
    """``(i, j)`` powers of ``u**i * v**j`` up to total ``degree``: 1, u, v, u^2, uv, v^2, ..."""
    return [(i, t - i) for t in range(degree + 1) for i in range(t, -1, -1)]


@functools.lru_cache(maxsize=16)
def _fit_basis(shape: tuple[int, int], step: int, degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The monomials at the fit's sample points and the powers of each axis for evaluating the fit.

    Cached per view shape and degree: numpy's integer powers of arrays cost more than the fit itself.
    Each axis runs over [-1, 1] (a square view and a wide one are fitted alike).
    """
    axis_v, axis_u = (np.linspace(-1.0, 1.0, n, dtype=np.float64) for n in shape)
    v, u = np.meshgrid(axis_v[::step], axis_u[::step], indexing="ij")
    powers = _monomials(degree)
    basis = np.stack([u**i * v**j for i, j in powers], axis=-1).reshape(-1, len(powers))
    exponents = np.arange(degree + 1)[None, :]
    powers_v, powers_u = axis_v[:, None] ** exponents, axis_u[:, None] ** exponents
    for a in (basis, powers_v, powers_u):
        a.flags.writeable = False
    return basis, powers_v, powers_u


def support_surface(depth: np.ndarray, degree: int = 2, step: int = 4, rounds: int = 4) -> np.ndarray | None:
    """Robust polynomial fit (total ``degree``) of the dominant surface (the table) under the view.

    A tilted table spans tens of centimetres of depth across a frame while objects stand a few
    centimetres proud of it; subtracting the fitted surface turns depth into height above the
    support, which is what says where an object is and what shape it has, whatever the camera's
    tilt or distance. Trimmed least squares: pixels far from the current fit (the objects, the
    floor beyond the table's edge) are dropped before the next round.

    Why the degree is a parameter: a plane is nearly linear in Z-depth, but depth given as range
    along each ray (Cornell's) bends a plane into a bowl whose quartic part a quadratic cannot
    follow. On Cornell frames a quadratic leaves a ridge of about +-2 cm across the table, as tall
    as sunglasses or a marker (docs/measurements.md, "Support surface").
    """
    powers = _monomials(degree)
    basis, pv, pu = _fit_basis(depth.shape, step, degree)
    z = depth[::step, ::step].astype(np.float64).reshape(-1)
    keep = np.isfinite(z)
    enough = max(12, 2 * len(powers))
    if keep.sum() < enough:
        return None
    for _ in range(rounds):
        a = basis[keep]
        # The normal equations: ~50x faster than lstsq on 3,136 points, and as exact here.
        coef = np.linalg.solve(a.T @ a + 1e-9 * np.eye(len(powers)), a.T @ z[keep])
        residual = z - basis @ coef
        spread = np.median(np.abs(residual[keep])) * 1.4826
        keep = np.isfinite(z) & (np.abs(residual) < max(2.5 * spread, 0.004))
        if keep.sum() < enough:
            return None
    # Evaluated as (powers of v) @ C @ (powers of u)^T: two small matrix products, not h*w monomials.
    c = np.zeros((degree + 1, degree + 1))
    for (i, j), k in zip(powers, coef, strict=True):
        c[j, i] = k
    return (pv @ c @ pu.T).astype(np.float32)


def height_above(depth: np.ndarray, surface: np.ndarray | None) -> np.ndarray:
    """Metres above ``surface`` (0 where depth has a hole, everywhere when there is no surface)."""
    if surface is None:
        return np.zeros_like(depth, dtype=np.float32)
    return np.nan_to_num(surface - depth, nan=0.0).astype(np.float32)
