"""An independent rigid-body reference for any MJCF: Pinocchio, built from the compiled model.

The Pinocchio model is built from the *compiled* ``mujoco.MjModel`` (kinematic tree, joint
types, axes and anchors, body frames, masses, centres of mass, inertias, armature), never
from the XML: Pinocchio's own MJCF parser disagreed with MuJoCo by O(1) on several
dm_control suite models (issue #16), the compiled model is what MuJoCo simulates.

Conventions bridged here:

- hinge and slide: MuJoCo's angle / displacement is ``qpos − qpos0`` (``ref``) away from the
  compiled body frame; the joint rotates (translates) the body about its anchor ``jnt_pos``
  along ``jnt_axis``, both in the body frame. A body's joints compose in order, each about its
  own anchor: ``F = F_parent · X_body · Π_j (T(p_j) J_j(q_j) T(−p_j))``.
- ball: MuJoCo's quaternion is (w, x, y, z), Pinocchio's (x, y, z, w); the angular velocity
  is in the child frame on both sides.
- free (top-level bodies only): MuJoCo's velocity is (linear velocity of the body origin in
  the world frame, angular velocity in the body frame); Pinocchio's free-flyer has both in the
  body frame. With T = blockdiag(R, I) (R the body's orientation), q̇_mj = T v_pin, so
  M_mj = T M_pin Tᵀ, forces τ_mj = T τ_pin, and an acceleration a_mj corresponds to
  a_pin = Tᵀ a_mj + (−ω × v_body, 0) (the derivative of R). Pinocchio's Coriolis matrix
  becomes C_mj = T C_pin Tᵀ − M_mj Ṫ Tᵀ, which keeps Ṁ_mj = C_mj + C_mjᵀ.
- armature: given to Pinocchio (``model.armature``; its CRBA, RNEA and ABA include it), except
  a free joint's linear armature, which MuJoCo applies in world coordinates and is added to
  M_mj and τ_mj here (a·I is the same in both frames when isotropic; it need not be).

Passive forces are not rigid-body dynamics: joint springs and dampers are computed here from
the compiled stiffness, spring reference and damping by their defining formulas (MuJoCo's
docs: −k (q − q_spring), ball/free rotations by the quaternion difference, −b q̇).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from el_harness.errors import InputError, ModelError

EXTRA = "validate"
INSTALL_HINT = "pip install 'el-harness[validate]'"


class MissingReference(InputError):
    """Pinocchio (the ``validate`` extra) is not installed."""


def import_pinocchio():
    """Pinocchio's module, or MissingReference naming the extra that installs it."""
    try:
        import pinocchio
    except ImportError:
        raise MissingReference(f"the MuJoCo-vs-Pinocchio reference needs Pinocchio (PyPI 'pin'): "
                               f"{INSTALL_HINT}") from None
    return pinocchio


def available() -> bool:
    try:
        import_pinocchio()
    except MissingReference:
        return False
    return True


@dataclasses.dataclass
class Reference:
    """A Pinocchio model of a compiled MjModel, with the maps between their coordinates."""

    mj: mujoco.MjModel
    pin_model: object
    """``pinocchio.Model``; the dof order equals MuJoCo's (asserted at build)."""
    jnt_type: np.ndarray
    jnt_qposadr: np.ndarray
    jnt_dofadr: np.ndarray
    pin_idx_q: np.ndarray
    free: list
    """(MuJoCo qposadr, dofadr) per free joint."""
    free_lin_armature: np.ndarray
    """(nfree, 3): a free joint's linear armature, applied here in world coordinates."""
    gravity: np.ndarray
    moving_bodies: np.ndarray
    """MuJoCo body ids that move (have a joint on their path to the world) and carry mass."""
    body_joint: dict
    """MuJoCo body id -> (Pinocchio joint id, body frame relative to that joint's frame)."""

    @property
    def nv(self) -> int:
        return self.mj.nv

    def copy_model(self):
        return self.pin_model.copy() if hasattr(self.pin_model, "copy") else self.pin_model.__class__(self.pin_model)


def _se3(pin, quat_wxyz, pos):
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=float))
    return pin.SE3(R.reshape(3, 3), np.asarray(pos, dtype=float))


def pinocchio_inertia(pin, model: mujoco.MjModel, b: int):
    """Body ``b``'s ``pin.Inertia`` (mass, centre of mass and inertia in the body frame) from the
    compiled model: MuJoCo's principal inertia rotated by ``body_iquat``."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.body_iquat[b])
    R = R.reshape(3, 3)
    I = R @ np.diag(model.body_inertia[b]) @ R.T
    return pin.Inertia(float(model.body_mass[b]), model.body_ipos[b].copy(), I)


def build(model: mujoco.MjModel) -> Reference:
    """The Pinocchio model of a compiled MuJoCo model.

    Raises:
      MissingReference: Pinocchio is not installed.
      ModelError: no degrees of freedom, or a structure Pinocchio cannot represent here (a
        free joint below the top level).
    """
    pin = import_pinocchio()
    if model.nv == 0:
        raise ModelError("the model has no degrees of freedom: nothing to validate")
    J = mujoco.mjtJoint
    pm = pin.Model()
    disabled = int(model.opt.disableflags)
    g = np.zeros(3) if disabled & int(mujoco.mjtDisableBit.mjDSBL_GRAVITY) else model.opt.gravity.copy()
    pm.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
    body_joint = {0: (0, pin.SE3.Identity())}
    free, free_lin = [], []
    armature = np.zeros(model.nv)
    idx_q = np.empty(model.njnt, dtype=int)
    moving = []
    for b in range(1, model.nbody):
        parent = int(model.body_parentid[b])
        jp, X = body_joint[parent]
        X = X * _se3(pin, model.body_quat[b], model.body_pos[b])
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            t = int(model.jnt_type[j])
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
            p = model.jnt_pos[j].copy()
            axis = model.jnt_axis[j].copy()
            if t == J.mjJNT_FREE:
                if parent != 0:
                    raise ModelError(f"joint {name!r}: a free joint below the top level cannot be "
                                     "represented in the reference")
                jm, placement, X = pin.JointModelFreeFlyer(), pin.SE3.Identity(), pin.SE3.Identity()
            elif t == J.mjJNT_BALL:
                jm, placement = pin.JointModelSpherical(), X * pin.SE3(np.eye(3), p)
                X = pin.SE3(np.eye(3), -p)
            elif t == J.mjJNT_HINGE:
                jm, placement = pin.JointModelRevoluteUnaligned(axis), X * pin.SE3(np.eye(3), p)
                X = pin.SE3(np.eye(3), -p)
            elif t == J.mjJNT_SLIDE:
                jm, placement, X = pin.JointModelPrismaticUnaligned(axis), X, pin.SE3.Identity()
            else:  # pragma: no cover - MuJoCo has exactly these four joint types
                raise ModelError(f"joint {name!r}: unknown joint type {t}")
            jp = pm.addJoint(jp, jm, placement, name)
            idx_q[j] = pm.joints[jp].idx_q
            if pm.joints[jp].idx_v != model.jnt_dofadr[j]:
                raise ModelError(f"joint {name!r}: dof order differs between MuJoCo and the reference")
            d0, nvj = int(model.jnt_dofadr[j]), pm.joints[jp].nv
            armature[d0:d0 + nvj] = model.dof_armature[d0:d0 + nvj]
            if t == J.mjJNT_FREE:
                free.append((int(model.jnt_qposadr[j]), d0))
                free_lin.append(armature[d0:d0 + 3].copy())
                armature[d0:d0 + 3] = 0.0
        body_joint[b] = (jp, X)
        if jp != 0 and model.body_mass[b] > 0:
            pm.appendBodyToJoint(jp, pinocchio_inertia(pin, model, b), X)
            moving.append(b)
    pm.armature = armature
    if pm.nv != model.nv:
        raise ModelError(f"the reference has {pm.nv} degrees of freedom, MuJoCo {model.nv}")
    return Reference(mj=model, pin_model=pm, jnt_type=model.jnt_type.copy(),
                     jnt_qposadr=model.jnt_qposadr.copy(), jnt_dofadr=model.jnt_dofadr.copy(),
                     pin_idx_q=idx_q, free=free, free_lin_armature=np.array(free_lin).reshape(-1, 3),
                     gravity=g, moving_bodies=np.array(moving, dtype=int), body_joint=body_joint)


def _rot(quat_wxyz) -> np.ndarray:
    R = np.empty(9)
    q = np.asarray(quat_wxyz, dtype=float)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
    return R.reshape(3, 3)


def to_pinocchio(ref: Reference, qpos: np.ndarray):
    """Pinocchio's configuration for one MuJoCo ``qpos``, and each free joint's rotation R."""
    J = mujoco.mjtJoint
    q = np.empty(ref.pin_model.nq)
    m = ref.mj
    for j in range(m.njnt):
        a, iq, t = int(ref.jnt_qposadr[j]), int(ref.pin_idx_q[j]), int(ref.jnt_type[j])
        if t == J.mjJNT_FREE:
            w = qpos[a + 3:a + 7] / np.linalg.norm(qpos[a + 3:a + 7])
            q[iq:iq + 3] = qpos[a:a + 3]
            q[iq + 3:iq + 6], q[iq + 6] = w[1:], w[0]
        elif t == J.mjJNT_BALL:
            w = qpos[a:a + 4] / np.linalg.norm(qpos[a:a + 4])
            q[iq:iq + 3], q[iq + 3] = w[1:], w[0]
        else:
            q[iq] = qpos[a] - m.qpos0[a]
    Rs = [_rot(qpos[a + 3:a + 7]) for a, _ in ref.free]
    return q, Rs


@dataclasses.dataclass
class Terms:
    """Reference quantities at a batch of states, in MuJoCo's coordinates, shape (n, nv[, nv])."""

    M: np.ndarray
    bias: np.ndarray
    gravity: np.ndarray
    coriolis: np.ndarray | None = None
    inverse: np.ndarray | None = None
    forward: np.ndarray | None = None


def evaluate(ref: Reference, qpos, qvel, *, qacc=None, tau=None, coriolis=False, pin_model=None,
             what=("M", "bias")) -> Terms:
    """Reference M, bias (= C q̇ + G), G, and optionally inverse dynamics at ``qacc``
    (M q̈ + C q̇ + G), forward dynamics for generalized force ``tau`` (q̈ = M⁻¹ (τ − C q̇ − G))
    and the Coriolis matrix, all in MuJoCo's coordinates.

    Args:
      pin_model: a (perturbed) copy of ``ref.pin_model`` to evaluate instead.
      what: subset of "M", "bias" to compute (others follow from the keyword arguments).
    """
    pin = import_pinocchio()
    pm = ref.pin_model if pin_model is None else pin_model
    data = pm.createData()
    n, nv = qvel.shape
    zero = np.zeros(nv)
    out = {k: (np.empty((n, nv, nv)) if k in ("M", "coriolis") else np.empty((n, nv)))
           for k in ("M", "bias", "gravity", "coriolis", "inverse", "forward")}
    want_M = "M" in what or coriolis
    want_b = "bias" in what
    for i in range(n):
        q, Rs = to_pinocchio(ref, qpos[i])
        v = qvel[i].copy()
        dv = np.zeros(nv)  # a_pin − Tᵀ a_mj: the free joints' −ω × v_body
        for (_, d0), R in zip(ref.free, Rs):
            v[d0:d0 + 3] = R.T @ qvel[i, d0:d0 + 3]
            dv[d0:d0 + 3] = -np.cross(v[d0 + 3:d0 + 6], v[d0:d0 + 3])
        if want_M:
            M = pin.crba(pm, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            to_mj_matrix(ref, M, Rs)
            out["M"][i] = M
        if want_b:
            out["bias"][i] = _to_mj_force(ref, pin.rnea(pm, data, q, v, dv).copy(), Rs, None)
            out["gravity"][i] = _to_mj_force(ref, pin.computeGeneralizedGravity(pm, data, q).copy(), Rs, None)
        if qacc is not None:
            a = _acc_to_pin(ref, qacc[i], dv, Rs)
            out["inverse"][i] = _to_mj_force(ref, pin.rnea(pm, data, q, v, a).copy(), Rs, qacc[i])
        if tau is not None:
            t = tau[i].copy()
            # A free joint's linear armature acts in world coordinates: solve with the full M.
            if ref.free and np.any(ref.free_lin_armature):
                M = out["M"][i] if want_M else _mj_M(ref, pm, data, q, Rs)
                b = out["bias"][i] if want_b else _to_mj_force(ref, pin.rnea(pm, data, q, v, dv).copy(), Rs, None)
                out["forward"][i] = np.linalg.solve(M, t - b)
                continue
            for (_, d0), R in zip(ref.free, Rs):
                t[d0:d0 + 3] = R.T @ t[d0:d0 + 3]
            a_pin = pin.aba(pm, data, q, v, t).copy()
            out["forward"][i] = _acc_to_mj(ref, a_pin, dv, Rs)
        if coriolis:
            C = pin.computeCoriolisMatrix(pm, data, q, v).copy()
            out["coriolis"][i] = _coriolis_to_mj(ref, C, out["M"][i], Rs, qvel[i])
    return Terms(M=out["M"] if want_M else None, bias=out["bias"] if want_b else None,
                 gravity=out["gravity"] if want_b else None,
                 coriolis=out["coriolis"] if coriolis else None,
                 inverse=out["inverse"] if qacc is not None else None,
                 forward=out["forward"] if tau is not None else None)


def _mj_M(ref, pm, data, q, Rs):
    pin = import_pinocchio()
    M = pin.crba(pm, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    to_mj_matrix(ref, M, Rs)
    return M


def to_mj_matrix(ref, M, Rs):
    """In place: M_mj = T M_pin Tᵀ, plus the free joints' linear armature."""
    for k, ((_, d0), R) in enumerate(zip(ref.free, Rs)):
        s = slice(d0, d0 + 3)
        M[s, :] = R @ M[s, :]
        M[:, s] = M[:, s] @ R.T
        M[s, s] += np.diag(ref.free_lin_armature[k])


def _to_mj_force(ref, tau, Rs, qacc):
    for k, ((_, d0), R) in enumerate(zip(ref.free, Rs)):
        tau[d0:d0 + 3] = R @ tau[d0:d0 + 3]
        if qacc is not None:
            tau[d0:d0 + 3] += ref.free_lin_armature[k] * qacc[d0:d0 + 3]
    return tau


def _acc_to_pin(ref, qacc, dv, Rs):
    a = qacc.copy()
    for (_, d0), R in zip(ref.free, Rs):
        a[d0:d0 + 3] = R.T @ qacc[d0:d0 + 3]
    return a + dv


def _acc_to_mj(ref, a_pin, dv, Rs):
    a = a_pin - dv
    for (_, d0), R in zip(ref.free, Rs):
        a[d0:d0 + 3] = R @ a[d0:d0 + 3]
    return a


def _coriolis_to_mj(ref, C, M_mj, Rs, qvel):
    """C_mj = T C_pin Tᵀ − M_mj Ṫ Tᵀ, with Ṫ Tᵀ = blockdiag(R [ω]× Rᵀ, 0) per free joint."""
    C = C.copy()
    for (_, d0), R in zip(ref.free, Rs):
        s = slice(d0, d0 + 3)
        C[s, :] = R @ C[s, :]
        C[:, s] = C[:, s] @ R.T
    for (_, d0), R in zip(ref.free, Rs):
        s = slice(d0, d0 + 3)
        w = qvel[d0 + 3:d0 + 6]
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        C[:, s] -= M_mj[:, s] @ (R @ W @ R.T)
    return C


# --- passive forces: joint springs and dampers from their defining formulas -------------

def _quat_diff(qa, qb) -> np.ndarray:
    """Rotation vector r with qb ⊗ exp(r) = qa (MuJoCo's mju_subQuat), angle in [−π, π]."""
    qa = qa / np.linalg.norm(qa)
    qb = qb / np.linalg.norm(qb)
    w = qb[0] * qa[0] + qb[1:] @ qa[1:]
    xyz = qb[0] * qa[1:] - qa[0] * qb[1:] - np.cross(qb[1:], qa[1:])
    if w < 0:
        w, xyz = -w, -xyz
    s = np.linalg.norm(xyz)
    if s == 0.0:
        return np.zeros(3)
    return xyz / s * (2.0 * math.atan2(s, w))


def passive_terms(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                  stiffness=None, damping=None):
    """Joint spring and damper forces (n, nv) each, from jnt_stiffness, qpos_spring, dof_damping."""
    J = mujoco.mjtJoint
    k = model.jnt_stiffness if stiffness is None else stiffness
    b = model.dof_damping if damping is None else damping
    disabled = int(model.opt.disableflags)
    n = qpos.shape[0]
    spring = np.zeros((n, model.nv))
    damper = np.zeros((n, model.nv)) if disabled & int(mujoco.mjtDisableBit.mjDSBL_DAMPER) else -b * qvel
    if disabled & int(mujoco.mjtDisableBit.mjDSBL_SPRING):
        return spring, damper
    ref = model.qpos_spring
    for j in range(model.njnt):
        if k[j] == 0:
            continue
        a, d, t = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), int(model.jnt_type[j])
        if t in (J.mjJNT_HINGE, J.mjJNT_SLIDE):
            spring[:, d] = -k[j] * (qpos[:, a] - ref[a])
        elif t == J.mjJNT_BALL:
            for i in range(n):
                spring[i, d:d + 3] = -k[j] * _quat_diff(qpos[i, a:a + 4], ref[a:a + 4])
        else:
            spring[:, d:d + 3] = -k[j] * (qpos[:, a:a + 3] - ref[a:a + 3])
            for i in range(n):
                spring[i, d + 3:d + 6] = -k[j] * _quat_diff(qpos[i, a + 3:a + 7], ref[a + 3:a + 7])
    return spring, damper


def passive_exclusions(model: mujoco.MjModel) -> list[str]:
    """Why the spring/damper comparison cannot be made on this model (empty: it can)."""
    out = []
    if model.ntendon and (np.any(model.tendon_stiffness != 0) or np.any(model.tendon_damping != 0)):
        out.append("tendon springs/dampers (they enter qfrc_spring/qfrc_damper through tendon "
                   "Jacobians, which the rigid-body reference does not model)")
    for field in ("jnt_stiffnesspoly", "dof_dampingpoly", "tendon_stiffnesspoly", "tendon_dampingpoly"):
        if np.any(getattr(model, field, np.zeros(1)) != 0):
            out.append(f"nonlinear spring/damper coefficients ({field})")
    for field in ("jnt_springyield", "tendon_springyield"):
        if np.any(getattr(model, field, np.zeros(1)) != 0):
            out.append(f"yielding springs ({field})")
    if getattr(model, "nflex", 0):
        out.append("flex elasticity and damping")
    return out
