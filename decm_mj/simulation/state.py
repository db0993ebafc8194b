"""The ONE place that converts between MuJoCo's coordinates and the paper state.

MuJoCo (models/quad2d.xml): qpos = [p_x, p_z, phi] (slide px, slide pz, hinge phi with axis
0 -1 0, so qpos[2] is the paper's phi), qvel = [p_x', p_z', phi'] (world-frame slide
velocities). Paper: x = [p_x, p_z, phi, v_x, v_z, phidot] with *body-frame* velocities

    v_x =  cos(phi) p_x' + sin(phi) p_z'        p_x' = v_x cos(phi) - v_z sin(phi)
    v_z = -sin(phi) p_x' + cos(phi) p_z'        p_z' = v_x sin(phi) + v_z cos(phi)

(body x = (cos phi, sin phi) and body z = (-sin phi, cos phi) in the (x, z) plane).

Array functions take any leading batch shape. :class:`StateView` is the allocation-free
scalar version for the per-step callback (it caches the qpos/qvel array views once).
"""

from __future__ import annotations

import math

import numpy as np

from decm_mj.params import STATE_DIM


def world_to_body_velocity(phi: np.ndarray, vw_x: np.ndarray, vw_z: np.ndarray):
    """Body-frame (v_x, v_z) from world-frame (p_x', p_z') at angle phi (rad); m/s."""
    c, s = np.cos(phi), np.sin(phi)
    return c * vw_x + s * vw_z, -s * vw_x + c * vw_z


def body_to_world_velocity(phi: np.ndarray, v_x: np.ndarray, v_z: np.ndarray):
    """World-frame (p_x', p_z') from body-frame (v_x, v_z) at angle phi (rad); m/s."""
    c, s = np.cos(phi), np.sin(phi)
    return c * v_x - s * v_z, s * v_x + c * v_z


def _check_tail(name: str, a: np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (n,):
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def paper_state(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Paper state (..., 6) from MuJoCo qpos (..., 3) and world-frame qvel (..., 3)."""
    qpos, qvel = _check_tail("qpos", qpos, 3), _check_tail("qvel", qvel, 3)
    x = np.empty((*np.broadcast_shapes(qpos.shape, qvel.shape)[:-1], STATE_DIM))
    x[..., 0:3] = qpos
    x[..., 3], x[..., 4] = world_to_body_velocity(qpos[..., 2], qvel[..., 0], qvel[..., 1])
    x[..., 5] = qvel[..., 2]
    return x


def mujoco_coordinates(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (..., 3), qvel (..., 3)) from paper states (..., 6)."""
    x = _check_tail("x", x, STATE_DIM)
    qpos = x[..., 0:3].copy()
    qvel = np.empty_like(qpos)
    qvel[..., 0], qvel[..., 1] = body_to_world_velocity(x[..., 2], x[..., 3], x[..., 4])
    qvel[..., 2] = x[..., 5]
    return qpos, qvel


def paper_state_derivative(qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """x' (..., 6) of the paper state from MuJoCo qpos, qvel and qacc (..., 3) each.

    p' = qvel[:2], phi' = qvel[2], phidot' = qacc[2], and the body-frame velocity
    derivative v' = R(phi)^T (a_w - phidot S v_w) with R^T the world-to-body rotation:
    v_x' = c a_x + s a_z + phidot (-s p_x' + c p_z'), v_z' = -s a_x + c a_z - phidot
    (c p_x' + s p_z').
    """
    qpos, qvel, qacc = (_check_tail(n, a, 3) for n, a in
                        (("qpos", qpos), ("qvel", qvel), ("qacc", qacc)))
    phi, w = qpos[..., 2], qvel[..., 2]
    c, s = np.cos(phi), np.sin(phi)
    xd = np.empty((*np.broadcast_shapes(qpos.shape, qvel.shape, qacc.shape)[:-1], STATE_DIM))
    xd[..., 0:3] = qvel
    xd[..., 3] = c * qacc[..., 0] + s * qacc[..., 1] + w * (-s * qvel[..., 0] + c * qvel[..., 1])
    xd[..., 4] = -s * qacc[..., 0] + c * qacc[..., 1] - w * (c * qvel[..., 0] + s * qvel[..., 1])
    xd[..., 5] = qacc[..., 2]
    return xd


def read_state(data, out: np.ndarray | None = None) -> np.ndarray:
    """Paper state (6,) of a ``mujoco.MjData`` (allocates unless ``out`` is given)."""
    out = np.empty(STATE_DIM) if out is None else out
    StateView(data).read(out)
    return out


def write_state(data, x: np.ndarray) -> None:
    """Set ``data.qpos`` and ``data.qvel`` from a paper state (6,)."""
    x = _check_tail("x", x, STATE_DIM)
    if x.shape != (STATE_DIM,):
        raise ValueError(f"write_state takes one state (6,), got shape {x.shape}")
    qpos, qvel = mujoco_coordinates(x)
    data.qpos[:3] = qpos
    data.qvel[:3] = qvel


class StateView:
    """Allocation-free conversion bound to one ``MjData`` (views cached once).

    ``read(out)`` fills a preallocated (6,) array with the paper state, ``write(x)`` sets
    qpos/qvel, using scalar math (a few hundred ns instead of numpy's per-call overhead).
    """

    __slots__ = ("_qpos", "_qvel")

    def __init__(self, data) -> None:
        self._qpos = data.qpos
        self._qvel = data.qvel

    def read(self, out: np.ndarray) -> np.ndarray:
        out[:] = self.read_list()
        return out

    def read_list(self) -> list[float]:
        """The paper state as a Python list of 6 floats (cheapest for scalar code)."""
        px, pz, phi = self._qpos.tolist()
        wx, wz, w = self._qvel.tolist()
        c, s = math.cos(phi), math.sin(phi)
        return [px, pz, phi, c * wx + s * wz, -s * wx + c * wz, w]

    def write(self, x) -> None:
        phi = float(x[2])
        c, s = math.cos(phi), math.sin(phi)
        self._qpos[0] = x[0]
        self._qpos[1] = x[1]
        self._qpos[2] = phi
        self._qvel[0] = c * x[3] - s * x[4]
        self._qvel[1] = s * x[3] + c * x[4]
        self._qvel[2] = x[5]


__all__ = [
    "StateView", "body_to_world_velocity", "mujoco_coordinates", "paper_state",
    "paper_state_derivative", "read_state", "world_to_body_velocity",
]
