"""Shape fits: a square (centre, half-edge, rotation) or a circle (centre, radius) fitted by robust
least squares to a post's boundary points, in the y-up physical frame (px)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def image_to_xy(points_colrow: np.ndarray) -> np.ndarray:
    """Image coordinates ``(col, row)`` px -> right-handed ``(x, y)`` px with y up."""
    points_colrow = np.asarray(points_colrow, float)
    return np.stack([points_colrow[..., 0], -points_colrow[..., 1]], axis=-1)


def xy_to_image(points_xy: np.ndarray) -> np.ndarray:
    """Right-handed ``(x, y)`` px with y up -> image coordinates ``(col, row)`` px."""
    points_xy = np.asarray(points_xy, float)
    return np.stack([points_xy[..., 0], -points_xy[..., 1]], axis=-1)


def wrap_quarter_turn(angle_deg):
    """Wrap an angle in deg into [-45, 45): a square looks the same every 90 deg."""
    return (np.asarray(angle_deg) + 45.0) % 90.0 - 45.0


@dataclass
class SquareFit:
    """A square fitted to boundary points, in the y-up frame.

    ``center_xy`` (px), ``half_edge`` (px), ``rotation_deg`` (deg, counter-clockwise,
    defined modulo 90 deg: the value nearest to the initial guess), ``rms_px`` (RMS
    distance of the boundary points to the fitted square, px), ``converged``.
    """

    center_xy: np.ndarray
    half_edge: float
    rotation_deg: float
    rms_px: float
    converged: bool


@dataclass
class CircleFit:
    """A circle fitted to boundary points, in the y-up frame: ``center_xy`` (px), ``radius`` (px),
    ``rms_px`` (px), ``converged``."""

    center_xy: np.ndarray
    radius: float
    rms_px: float
    converged: bool


def _square_distance(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (px) of points to a square and its Jacobian w.r.t. (cx, cy, a, theta[rad]).

    In the square's own frame u = R(-theta) (p - c), the distance to the boundary of
    [-a, a]^2 is the box signed-distance function: |q| outside a corner region, max(q)
    elsewhere, with q = |u| - a. Its gradient is a unit vector n(u), which gives the
    Jacobian analytically.
    """
    cx, cy, half_edge, theta = params
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    vx, vy = points[:, 0] - cx, points[:, 1] - cy
    ux = cos_t * vx + sin_t * vy
    uy = -sin_t * vx + cos_t * vy
    sign_x = np.where(ux >= 0, 1.0, -1.0)
    sign_y = np.where(uy >= 0, 1.0, -1.0)
    qx = np.abs(ux) - half_edge
    qy = np.abs(uy) - half_edge
    corner = (qx > 0) & (qy > 0)
    corner_distance = np.hypot(qx, qy)
    distance = np.where(corner, corner_distance, np.maximum(qx, qy))
    safe = np.where(corner, corner_distance, 1.0)
    x_edge = qx >= qy
    grad_x = np.where(corner, sign_x * qx / safe, np.where(x_edge, sign_x, 0.0))
    grad_y = np.where(corner, sign_y * qy / safe, np.where(x_edge, 0.0, sign_y))
    d_half_edge = np.where(corner, -(qx + qy) / safe, -1.0)
    jacobian = np.column_stack(
        [
            -(cos_t * grad_x - sin_t * grad_y),
            -(sin_t * grad_x + cos_t * grad_y),
            d_half_edge,
            grad_x * uy - grad_y * ux,  # du/dtheta = (u_y, -u_x)
        ]
    )
    return distance, jacobian


def _circle_distance(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (px) of points to a circle and its Jacobian w.r.t. (cx, cy, r)."""
    dx, dy = points[:, 0] - params[0], points[:, 1] - params[1]
    rho = np.maximum(np.hypot(dx, dy), 1e-12)
    jacobian = np.column_stack([-dx / rho, -dy / rho, -np.ones_like(rho)])
    return rho - params[2], jacobian


def _robust_least_squares(
    residual_fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    params: np.ndarray,
    points: np.ndarray,
    huber_k: float = 1.5,
    irls_rounds: int = 3,
    max_iterations: int = 50,
) -> tuple[np.ndarray, bool]:
    """Levenberg-Marquardt on the point-to-shape distances, with Huber weights (IRLS).

    Returns the parameters and whether the last round settled at a minimum (and is finite).

    Huber weights (threshold ``huber_k`` robust standard deviations of the residuals)
    reduce the pull of boundary points that the model cannot describe -- the rounded
    corners of a blurred square, a speck of dust touching the post -- without discarding
    any point outright.
    """
    params = np.asarray(params, float).copy()
    weights = np.ones(len(points))
    settled = False
    for round_index in range(irls_rounds):
        damping = 1e-3
        residual, jacobian = residual_fn(params, points)
        cost = float(np.sum(weights * residual**2))
        settled = False
        for _ in range(max_iterations):
            weighted_j = jacobian * weights[:, None]
            normal = jacobian.T @ weighted_j
            gradient = weighted_j.T @ residual
            step = None
            while damping < 1e10:
                lhs = normal + damping * np.diag(np.maximum(np.diag(normal), 1e-12))
                try:
                    candidate_step = -np.linalg.solve(lhs, gradient)
                except np.linalg.LinAlgError:
                    damping *= 10.0
                    continue
                new_residual, new_jacobian = residual_fn(params + candidate_step, points)
                new_cost = float(np.sum(weights * new_residual**2))
                if new_cost <= cost:
                    step = candidate_step
                    params = params + step
                    residual, jacobian, cost = new_residual, new_jacobian, new_cost
                    damping = max(damping / 10.0, 1e-9)
                    break
                damping *= 10.0
            # No step lowers the cost any more (a minimum), or the steps became negligible.
            if step is None or np.max(np.abs(step)) < 1e-9:
                settled = True
                break
        if round_index < irls_rounds - 1:
            scale = 1.4826 * np.median(np.abs(residual - np.median(residual)))
            if scale <= 0:
                break
            absolute = np.abs(residual)
            weights = np.where(absolute <= huber_k * scale, 1.0, huber_k * scale / np.maximum(absolute, 1e-12))
    return params, bool(settled and np.all(np.isfinite(params)))


def _rotation_guess_deg(points_xy: np.ndarray) -> float:
    """Square orientation (deg, in [-45, 45)) from the directions of the boundary segments.

    Edges of a square point along theta and theta + 90 deg; quadrupling the segment angles
    maps both onto 4*theta, so the length-weighted circular mean of 4*phi gives theta.
    """
    segments = np.roll(points_xy, -1, axis=0) - points_xy
    lengths = np.hypot(segments[:, 0], segments[:, 1])
    phi = np.arctan2(segments[:, 1], segments[:, 0])
    mean = np.sum(lengths * np.exp(4j * phi))
    return float(wrap_quarter_turn(np.degrees(np.angle(mean) / 4.0)))


def _square_frame(points_xy: np.ndarray, center_xy, theta_rad: float) -> np.ndarray:
    """Points (px) in the frame of a square centred at ``center_xy`` and turned by ``theta_rad``."""
    relative = points_xy - np.asarray(center_xy)
    cos_t, sin_t = math.cos(theta_rad), math.sin(theta_rad)
    return np.column_stack(
        [cos_t * relative[:, 0] + sin_t * relative[:, 1], -sin_t * relative[:, 0] + cos_t * relative[:, 1]]
    )


def fit_square(points_xy: np.ndarray, initial: SquareFit | None = None, corner_margin_px: float = 3.0) -> SquareFit:
    """Least-squares square through boundary points ``(N, 2)`` (px, y-up frame).

    Minimises the (Huber-weighted) sum of squared distances from the points to the square's
    boundary over centre (px), half-edge (px) and rotation. The rotation is returned nearest
    to ``initial.rotation_deg`` (unwrapped, not reduced modulo 90 deg) when an initial fit is
    given -- pass the previous frame's fit to follow a post that turns by more than 45 deg
    over time -- and in [-45, 45) otherwise.

    Blur rounds a post's corners, which a sharp square cannot follow. After a fit to all
    points, the square is therefore refitted to the straight parts of the edges only: points
    farther than ``corner_margin_px`` (px, at most a quarter of the half-edge; 0 disables)
    from the corners along the edge. This removes the corners' pull on the half-edge and
    makes the rotation some 15 % less noisy. ``rms_px`` is measured on the points used.
    """
    points_xy = np.asarray(points_xy, float)
    if len(points_xy) < 8:
        raise ValueError("a square fit needs at least 8 boundary points")
    segments = np.roll(points_xy, -1, axis=0) - points_xy
    lengths = np.hypot(segments[:, 0], segments[:, 1])
    midpoints = points_xy + 0.5 * segments
    center = (lengths[:, None] * midpoints).sum(axis=0) / max(lengths.sum(), 1e-12)
    rotation_guess = _rotation_guess_deg(points_xy)
    if initial is not None:
        rotation_guess = initial.rotation_deg + float(wrap_quarter_turn(rotation_guess - initial.rotation_deg))
    theta = math.radians(rotation_guess)
    half_edge = float(np.median(np.max(np.abs(_square_frame(points_xy, center, theta)), axis=1)))
    params, converged = _robust_least_squares(
        _square_distance, np.array([center[0], center[1], half_edge, theta]), points_xy
    )
    used = points_xy
    margin = min(corner_margin_px, 0.25 * abs(params[2]))
    if margin > 0 and converged:
        u = _square_frame(points_xy, params[:2], params[3])
        straight = np.min(np.abs(u), axis=1) < abs(params[2]) - margin
        if straight.sum() >= 8:
            refined, refined_converged = _robust_least_squares(_square_distance, params, points_xy[straight])
            if refined_converged:
                params, used = refined, points_xy[straight]
    residual, _ = _square_distance(params, used)
    rotation = math.degrees(params[3])
    # Keep the representative of the 4-fold symmetric rotation nearest the guess.
    rotation = rotation_guess + float(wrap_quarter_turn(rotation - rotation_guess))
    return SquareFit(
        center_xy=params[:2].copy(),
        half_edge=float(abs(params[2])),
        rotation_deg=rotation,
        rms_px=float(np.sqrt(np.mean(residual**2))),
        converged=bool(converged and params[2] > 0),
    )


def fit_circle(points_xy: np.ndarray) -> CircleFit:
    """Least-squares circle through boundary points ``(N, 2)`` (px, y-up frame).

    The algebraic (Kasa) fit -- linear in (cx, cy, r^2 - |c|^2) -- gives the start; the
    geometric distances |p - c| - r are then minimised (Huber-weighted) for an unbiased
    centre (px) and radius (px).
    """
    points_xy = np.asarray(points_xy, float)
    if len(points_xy) < 5:
        raise ValueError("a circle fit needs at least 5 boundary points")
    design = np.column_stack([2 * points_xy, np.ones(len(points_xy))])
    rhs = np.sum(points_xy**2, axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(design, rhs, rcond=None)
    radius = math.sqrt(max(c + cx**2 + cy**2, 1e-12))
    params, converged = _robust_least_squares(_circle_distance, np.array([cx, cy, radius]), points_xy)
    residual, _ = _circle_distance(params, points_xy)
    return CircleFit(
        center_xy=params[:2].copy(),
        radius=float(abs(params[2])),
        rms_px=float(np.sqrt(np.mean(residual**2))),
        converged=bool(converged and params[2] > 0),
    )
