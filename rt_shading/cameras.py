"""The pinhole camera, matching Mitsuba's ``perspective`` sensor exactly.

``fov`` is horizontal. f = normalize(target - position), right = normalize(f x up),
up' = right x f. Film point (x, y) in [0, 1]^2 (0, 0 top-left) looks along
f + (2x - 1) tan(fov/2) right + (1 - 2y) tan(fov/2) (H/W) up'. near/far clip perpendicular to f.
Matrices are float64 4x4, column vectors (p_clip = clip_from_world @ p_world).
"""

from __future__ import annotations

import math

import numpy as np

from validate.scene.model import Camera


def camera_basis(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up') unit vectors in world space."""
    f = np.subtract(camera.target, camera.position).astype(np.float64)
    f /= np.linalg.norm(f)
    right = np.cross(f, np.asarray(camera.up, np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    return f, right, up


def camera_from_world(camera: Camera) -> np.ndarray:
    """World -> camera (OpenGL eye space: +X right, +Y up, looking down -Z)."""
    f, right, up = camera_basis(camera)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = right, up, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(camera.position, np.float64)
    return m


def clip_from_camera(camera: Camera, width: int, height: int) -> np.ndarray:
    """OpenGL perspective projection with the horizontal fov and the image's aspect ratio."""
    tan_x = math.tan(math.radians(camera.fov) / 2.0)
    tan_y = tan_x * height / width
    n, f = camera.near, camera.far
    m = np.zeros((4, 4))
    m[0, 0] = 1.0 / tan_x
    m[1, 1] = 1.0 / tan_y
    m[2, 2] = -(f + n) / (f - n)
    m[2, 3] = -2.0 * f * n / (f - n)
    m[3, 2] = -1.0
    return m


def clip_from_world(camera: Camera, width: int, height: int) -> np.ndarray:
    return clip_from_camera(camera, width, height) @ camera_from_world(camera)


def film_ray_direction(camera: Camera, width: int, height: int, x: float, y: float) -> np.ndarray:
    """Unit world-space direction through film point (x, y) (for tests and diagnostics)."""
    f, right, up = camera_basis(camera)
    t = math.tan(math.radians(camera.fov) / 2.0)
    d = f + (2 * x - 1) * t * right + (1 - 2 * y) * t * (height / width) * up
    return d / np.linalg.norm(d)
